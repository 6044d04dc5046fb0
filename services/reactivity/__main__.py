"""`python -m services.reactivity`: start the reactivity service process."""

import sys

from common.runtime import main_for
from services.reactivity.service import ReactivityService

if __name__ == "__main__":
    sys.exit(main_for(ReactivityService))
