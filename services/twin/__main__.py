"""`python -m services.twin`: start the twin service process."""

import sys

from common.runtime import main_for
from services.twin.service import TwinService

if __name__ == "__main__":
    sys.exit(main_for(TwinService))
