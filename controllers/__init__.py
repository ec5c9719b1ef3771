"""Newton's-method potential-field control of redundant serial arms.

Simulator-agnostic: numpy, numba and python-fcl only, so the same code can drive
a simulated or a real robot. The pieces, one per module:

* :mod:`~controllers.chain`, :mod:`~controllers.kinematics`: the arm, forward
  kinematics and partial Jacobians;
* :mod:`~controllers.shapes`, :mod:`~controllers.distance`,
  :mod:`~controllers.fcl_geometry`: collision shapes and closest points;
* :mod:`~controllers.potentials`, :mod:`~controllers.field`: the potential
  terms and the total potential's joint-space gradient and Hessian;
* :mod:`~controllers.newton`, :mod:`~controllers.gradient`,
  :mod:`~controllers.momentum`: the three controllers;
* :mod:`~controllers.planner`, :mod:`~controllers.sweep`: iterate to the goal,
  certifying every step against the obstacles;
* :mod:`~controllers.ik`, :mod:`~controllers.damper`: damped-least-squares IK
  and the velocity damper of the per-tick controllers;
* :mod:`~controllers.bounded`, :mod:`~controllers.waypoint`,
  :mod:`~controllers.lookahead`: a controller bounded to one control tick, a
  detour through a waypoint, and the model lookahead that picks one to escape
  a local minimum;
* :mod:`~controllers.paper`: the paper's scenes and parameters.
"""

from controllers.bounded import BoundedController
from controllers.chain import SerialChain, planar_arm
from controllers.controller import Controller, ControlStep, InCollisionError, StepDiagnostics
from controllers.damper import compute_damper_scale
from controllers.distance import Proximity, compute_proximity
from controllers.field import FieldEvaluation, NearestObstacles, PotentialField, Violation
from controllers.gradient import GradientController
from controllers.ik import IKResult, solve_ik
from controllers.kinematics import ChainPose, compute_point_jacobian, forward_kinematics
from controllers.lookahead import Route, choose_route, sample_waypoints
from controllers.momentum import MomentumController
from controllers.newton import DampingParams, NewtonController
from controllers.planner import GOAL_TOLERANCE, PlanResult, plan
from controllers.potentials import AttractionParams, PotentialParams, RepulsionParams
from controllers.shapes import Box, Capsule, Obstacle, Sphere
from controllers.waypoint import WaypointController

__all__ = [
    "GOAL_TOLERANCE",
    "AttractionParams",
    "BoundedController",
    "Box",
    "Capsule",
    "ChainPose",
    "ControlStep",
    "Controller",
    "DampingParams",
    "FieldEvaluation",
    "GradientController",
    "IKResult",
    "InCollisionError",
    "MomentumController",
    "NearestObstacles",
    "NewtonController",
    "Obstacle",
    "PlanResult",
    "PotentialField",
    "PotentialParams",
    "Proximity",
    "RepulsionParams",
    "Route",
    "SerialChain",
    "Sphere",
    "StepDiagnostics",
    "Violation",
    "WaypointController",
    "choose_route",
    "compute_damper_scale",
    "compute_point_jacobian",
    "compute_proximity",
    "forward_kinematics",
    "plan",
    "planar_arm",
    "sample_waypoints",
    "solve_ik",
]
