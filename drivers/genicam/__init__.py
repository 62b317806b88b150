"""genicam."""
