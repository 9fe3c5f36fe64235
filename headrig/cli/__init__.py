"""headrig command-line interface (subcommands are listed in headrig.registry.COMMANDS)."""
