"""``python -m shoal.sitl HOSTSPEC``: one SITL host process, as the launcher starts it
(:func:`shoal.sitl.host.host_main`; HOSTSPEC is the JSON the launcher writes)."""

import json
import sys

from shoal.sitl.host import host_main

if __name__ == "__main__":
    sys.exit(host_main(json.loads(sys.argv[1])))
