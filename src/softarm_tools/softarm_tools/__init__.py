"""The ``softarm`` command: verbs that parse arguments and call the libraries."""
