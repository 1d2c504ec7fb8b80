"""Orchestration above the stages: collection corrected by a trained model's estimate, the paper's
paired evaluation (planner + simulator) and its report, and the one-command reproduction."""
