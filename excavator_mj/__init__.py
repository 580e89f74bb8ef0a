"""excavator_mj: a MuJoCo hydraulic excavator for identification and robust-control research.

Frame (used everywhere): planar x forward, z up, origin at the boom foot pin; joint angles
counter-clockwise positive in the x-z plane (MuJoCo hinge axis -y). SI units inside, radians.
Joint order everywhere: boom, arm, bucket.
"""

__version__ = "0.1.0"

JOINTS = ("boom", "arm", "bucket")

#: controller kinds (excavator_mj.controllers): P, P + feed-forward, + classical DOB, + H-infinity DOB
CONTROLLER_KINDS = ("p", "p+ff", "p+ff+dob", "p+ff+hinf-dob")
