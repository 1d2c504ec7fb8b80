"""Stage 5: the networks (GQN, GDN, IQN), their inputs and their training."""
