import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
for p in (os.path.join(HERE, '..'), os.path.join(HERE, '..', '..', 'ctamd_model')):
    p = os.path.abspath(p)
    if p not in sys.path:
        sys.path.insert(0, p)
