"""Tabular handlers for TabRIM: emission models, the prior-fitted network and its prior, and
the conditional backends."""
