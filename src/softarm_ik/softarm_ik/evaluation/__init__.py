"""Evaluation: offline tracking on a simulated arm, scoring runs from bags, the ablation."""
