"""`python -m services.recorder`: start the recorder service process."""

import sys

from common.runtime import main_for
from services.recorder.service import RecorderService

if __name__ == "__main__":
    sys.exit(main_for(RecorderService))
