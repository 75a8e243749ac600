"""Sub-commands of the ``mapof-service`` CLI, one module each (``configure`` + ``run``)."""
