"""Stage 6: the cascade planner (GQN -> GDN -> IQN), its variants, and the evaluation."""
