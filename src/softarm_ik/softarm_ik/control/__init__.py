"""Control, numpy only: the model file, the runtime, the inverse controller, trajectories."""
