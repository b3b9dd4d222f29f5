"""A control law and a plant model for pam-rigs from another package (see pyproject.toml)."""
