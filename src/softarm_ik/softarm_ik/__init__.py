"""Learning and control for the softarm wearable arm: datasets, dual LSTMs, runtime, controller."""
