"""The jobs a user runs, above the engine."""
