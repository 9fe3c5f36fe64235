"""The ``headrig`` command line (subcommands come from :data:`headrig.registry.COMMANDS`)."""
