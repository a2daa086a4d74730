"""Build the plant, controller and ground-vibration FMUs (implemented with the FMU issue)."""

import sys

if __name__ == "__main__":
    sys.exit("build_fmus.py: the FMUs are not built yet; see the README's status section")
