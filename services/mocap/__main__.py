"""``python -m services.mocap``: see :mod:`services.mocap.service`."""

import sys

from services.mocap.service import main

sys.exit(main())
