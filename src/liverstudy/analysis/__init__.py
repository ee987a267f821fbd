"""Statistics, tables and plots of results (no physics, no files other than the ones asked for)."""
