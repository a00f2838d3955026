"""``python -m ocp_toolbox.bench``: the same as ``ocp-toolbox bench``."""
import sys

from . import main

sys.exit(main())
