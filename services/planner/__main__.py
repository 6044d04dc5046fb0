"""`python -m services.planner`: start the planner service process."""

import sys

from common.runtime import main_for
from services.planner.service import PlannerService

if __name__ == "__main__":
    sys.exit(main_for(PlannerService))
