"""Scenes: protocols that drive the integrator (compaction, relaxation)."""
