"""qpik: redundancy resolution of robot arms by quadratic programming.

Equation numbers refer to chapter 3 of Asada & Slotine, "Kinematics II:
Differential Motion".
"""

from .analysis import DEFAULT_TOL as DEFAULT_TOL
from .analysis import JacobianAnalysis as JacobianAnalysis
from .analysis import analyze as analyze
from .backends import available_solvers as available_solvers
from .batch import ClusterError as ClusterError
from .batch import ik_batch as ik_batch
from .closure import close_loops as close_loops
from .collision import CollisionAvoidance as CollisionAvoidance
from .controller import Controller as Controller
from .errors import FrameNotFoundError as FrameNotFoundError
from .errors import LockedFrameError as LockedFrameError
from .errors import ObstacleError as ObstacleError
from .errors import QpikError as QpikError
from .errors import RobotLoadError as RobotLoadError
from .errors import SingularJacobianError as SingularJacobianError
from .errors import SolverError as SolverError
from .errors import TaskFileError as TaskFileError
from .hierarchy import HierarchyResult as HierarchyResult
from .hierarchy import solve_hierarchy as solve_hierarchy
from .inverse import damped_least_squares as damped_least_squares
from .inverse import nullspace_projector as nullspace_projector
from .inverse import resolved_rate as resolved_rate
from .inverse import weighted_min_norm as weighted_min_norm
from .inverse import weighted_pinv as weighted_pinv
from .jacobian import axis_jacobian as axis_jacobian
from .limits import joint_velocity_bounds as joint_velocity_bounds
from .obstacle import Obstacle as Obstacle
from .plant import MujocoPlant as MujocoPlant
from .position_ik import IKResult as IKResult
from .position_ik import IKSolver as IKSolver
from .position_ik import ik as ik
from .qp import VelocityQP as VelocityQP
from .qp import VelocityResult as VelocityResult
from .qp import solve_velocity_qp as solve_velocity_qp
from .reach import ReachabilityMap as ReachabilityMap
from .reach import reachability_map as reachability_map
from .robot import Robot as Robot
from .robot import list_robots as list_robots
from .robot import load_robot as load_robot
from .solution import Solution as Solution
from .status import Status as Status
from .support import SupportPolygon as SupportPolygon
from .taskfile import Scenario as Scenario
from .taskfile import load_task_file as load_task_file
from .tasks import BaseVelocityTask as BaseVelocityTask
from .tasks import CenterOfMassTask as CenterOfMassTask
from .tasks import ClosureTask as ClosureTask
from .tasks import ContactTask as ContactTask
from .tasks import ElbowTask as ElbowTask
from .tasks import GraspShapeTask as GraspShapeTask
from .tasks import GraspTask as GraspTask
from .tasks import JointLimitAvoidance as JointLimitAvoidance
from .tasks import LinearTask as LinearTask
from .tasks import Manipulability as Manipulability
from .tasks import OrientationTask as OrientationTask
from .tasks import PoseTask as PoseTask
from .tasks import PositionTask as PositionTask
from .tasks import PostureTask as PostureTask
from .tasks import RelativePoseTask as RelativePoseTask
from .tasks import RelativePositionTask as RelativePositionTask
from .tasks import SwivelTask as SwivelTask
from .tasks import Task as Task

__version__ = "0.1.0"
