"""`python -m services.executor`: start the executor service process."""

import sys

from common.runtime import main_for
from services.executor.service import ExecutorService

if __name__ == "__main__":
    sys.exit(main_for(ExecutorService))
