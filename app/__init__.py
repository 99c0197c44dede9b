"""IAGF-SA server: FastAPI routes, viser scene and GUI, input endpoints, sessions, CLI."""
