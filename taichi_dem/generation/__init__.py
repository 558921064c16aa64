"""Structure generation: particle sets, aggregates, films."""
