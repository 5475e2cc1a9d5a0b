"""``python -m ieho_jax`` runs the command-line interface."""

import sys

from ieho_jax.cli import main

sys.exit(main())
