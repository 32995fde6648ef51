"""Tasks: each maps a configuration to the pair (J, ṗ) that the resolution core consumes.

A task has a dimension m, an error e(q) and a Jacobian J (m x nv), and asks for the
task velocity ṗ = ṗ_ff + K·e. The controller calls ``bind`` once (frame ids resolved,
buffers allocated) and ``compute`` every step after the robot's kinematics have been
updated at q.
"""

from .base import Task as Task
from .closure import ClosureTask as ClosureTask
from .com import CenterOfMassTask as CenterOfMassTask
from .elbow import ElbowTask as ElbowTask
from .elbow import SwivelTask as SwivelTask
from .elbow import swivel_angle as swivel_angle
from .frame import ContactTask as ContactTask
from .frame import OrientationTask as OrientationTask
from .frame import PoseTask as PoseTask
from .frame import PositionTask as PositionTask
from .gradient import JointLimitAvoidance as JointLimitAvoidance
from .gradient import Manipulability as Manipulability
from .grasp import GraspShapeTask as GraspShapeTask
from .grasp import GraspTask as GraspTask
from .linear import BaseVelocityTask as BaseVelocityTask
from .linear import LinearTask as LinearTask
from .posture import PostureTask as PostureTask
from .relative import RelativePoseTask as RelativePoseTask
from .relative import RelativePositionTask as RelativePositionTask
