"""``python -m uptor_sim.cli``: the ``uptor-sim`` command without its script (e.g. under ``torchrun -m``)."""

import sys

from uptor_sim.cli import main

sys.exit(main())
