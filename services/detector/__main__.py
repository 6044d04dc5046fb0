"""`python -m services.detector`: start the detector service process."""

import sys

from common.runtime import main_for
from services.detector.service import DetectorService

if __name__ == "__main__":
    sys.exit(main_for(DetectorService))
