"""Development tooling of a source checkout (not installed with the package)."""
