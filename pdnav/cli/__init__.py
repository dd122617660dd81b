"""The ``pdnav`` command line. Each module in this package that defines ``register(groups)``
contributes its subcommands; see ``main.py``."""
