"""`python -m services.router`: start the router service process."""

import sys

from common.runtime import main_for
from services.router.service import RouterService

if __name__ == "__main__":
    sys.exit(main_for(RouterService))
