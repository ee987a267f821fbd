"""File formats and the conventions every output follows (provenance, atomic writes)."""
