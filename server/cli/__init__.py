"""The ``spar`` command line."""
