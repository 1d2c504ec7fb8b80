"""Stage 6: the cascade planner (GQN -> GDN -> IQN) and its variants."""
