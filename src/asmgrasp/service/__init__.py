"""Stage 7: the planning service."""
