"""Learning: the dual LSTMs, the paper's losses, the training loop, baselines (torch)."""
