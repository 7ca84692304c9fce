"""Small services for testing the runtime and the launcher (not part of a robot stack)."""
