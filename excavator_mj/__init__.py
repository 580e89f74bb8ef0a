"""excavator_mj: a MuJoCo hydraulic excavator for identification and robust-control research.

Frame (used everywhere): planar x forward, z up, origin at the boom foot pin; joint angles
counter-clockwise positive in the x-z plane (MuJoCo hinge axis -y). SI units inside, radians.
Joint order everywhere: boom, arm, bucket.
"""

__version__ = "0.1.0"

JOINTS = ("boom", "arm", "bucket")
