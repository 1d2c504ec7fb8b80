"""Stage 4: datasets (schema, store) and their collection."""
