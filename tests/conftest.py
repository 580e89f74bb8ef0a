import os
import sys

sys.path.insert(0, os.path.dirname(__file__))  # tests/planar_arm.py, the independent model
os.environ.setdefault("MPLBACKEND", "Agg")
