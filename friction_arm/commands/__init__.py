"""The verbs of the friction-arm command, one module each."""
