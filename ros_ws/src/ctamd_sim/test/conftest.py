import sys
from pathlib import Path

# Plain-pytest runs from the source tree (no colcon install needed).
_src = Path(__file__).resolve().parents[2]
for pkg in ('ctamd_sim', 'ctamd_model'):
    p = str(_src / pkg)
    if p not in sys.path:
        sys.path.insert(0, p)
