"""``python -m aircraft.vehicle``: one simulated vehicle from the shell (:func:`aircraft.vehicle.cli.cli`)."""

import sys

from aircraft.vehicle.cli import cli

if __name__ == "__main__":
    sys.exit(cli())
