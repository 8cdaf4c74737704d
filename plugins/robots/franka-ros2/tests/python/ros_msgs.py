"""The ROS 2 messages the franka-ros2 interop tests exchange, as cyclonedds IDL types.

DDS type names follow ROS 2's mapping (`pkg::msg::dds_::Type_`) and topic names get the `rt/`
prefix, as rmw_cyclonedds_cpp does, so these peers talk to any ROS 2 node.
"""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class BrokenPoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    """A PoseStamped cut short (only the header): what a buggy publisher might send."""

    header: Header


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class Joy(IdlStruct, typename="sensor_msgs::msg::dds_::Joy_"):
    header: Header
    axes: sequence[float32]
    buttons: sequence[int32]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


def stamp_now():
    import time

    ns = time.time_ns()
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(frame_id=""):
    return Header(stamp=stamp_now(), frame_id=frame_id)


def pose_stamped(pos, quat_xyzw, frame_id="fr3_link0"):
    x, y, z = pos
    qx, qy, qz, qw = quat_xyzw
    return PoseStamped(
        header=header(frame_id),
        pose=Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)),
    )


# franka_msgs/msg/FrankaRobotState as franka_ros2 (humble, 2023-12 on) defines it, with the
# geometry_msgs types it uses. Only the layout matters to a reader; the peer fills in zeros.

@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3
    torque: Vector3


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header
    wrench: Wrench


@dataclass
class Inertia(IdlStruct, typename="geometry_msgs::msg::dds_::Inertia_"):
    m: float64
    com: Vector3
    ixx: float64
    ixy: float64
    ixz: float64
    iyy: float64
    iyz: float64
    izz: float64


@dataclass
class InertiaStamped(IdlStruct, typename="geometry_msgs::msg::dds_::InertiaStamped_"):
    header: Header
    inertia: Inertia


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


@dataclass
class Accel(IdlStruct, typename="geometry_msgs::msg::dds_::Accel_"):
    linear: Vector3
    angular: Vector3


@dataclass
class AccelStamped(IdlStruct, typename="geometry_msgs::msg::dds_::AccelStamped_"):
    header: Header
    accel: Accel


@dataclass
class CollisionIndicators(IdlStruct, typename="franka_msgs::msg::dds_::CollisionIndicators_"):
    is_cartesian_linear_collision: Vector3
    is_cartesian_angular_collision: Vector3
    is_cartesian_linear_contact: Vector3
    is_cartesian_angular_contact: Vector3
    is_joint_collision: array[float64, 7]
    is_joint_contact: array[float64, 7]


@dataclass
class Elbow(IdlStruct, typename="franka_msgs::msg::dds_::Elbow_"):
    position: array[float64, 2]
    desired_position: array[float64, 2]
    commanded_position: array[float64, 2]
    commanded_velocity: array[float64, 2]
    commanded_acceleration: array[float64, 2]


ERRORS = [
    "joint_position_limits_violation", "cartesian_position_limits_violation",
    "self_collision_avoidance_violation", "joint_velocity_violation", "cartesian_velocity_violation",
    "force_control_safety_violation", "joint_reflex", "cartesian_reflex",
    "max_goal_pose_deviation_violation", "max_path_pose_deviation_violation",
    "cartesian_velocity_profile_safety_violation", "joint_position_motion_generator_start_pose_invalid",
    "joint_motion_generator_position_limits_violation", "joint_motion_generator_velocity_limits_violation",
    "joint_motion_generator_velocity_discontinuity", "joint_motion_generator_acceleration_discontinuity",
    "cartesian_position_motion_generator_start_pose_invalid", "cartesian_motion_generator_elbow_limit_violation",
    "cartesian_motion_generator_velocity_limits_violation", "cartesian_motion_generator_velocity_discontinuity",
    "cartesian_motion_generator_acceleration_discontinuity", "cartesian_motion_generator_elbow_sign_inconsistent",
    "cartesian_motion_generator_start_elbow_invalid", "cartesian_motion_generator_joint_position_limits_violation",
    "cartesian_motion_generator_joint_velocity_limits_violation",
    "cartesian_motion_generator_joint_velocity_discontinuity",
    "cartesian_motion_generator_joint_acceleration_discontinuity",
    "cartesian_position_motion_generator_invalid_frame", "force_controller_desired_force_tolerance_violation",
    "controller_torque_discontinuity", "start_elbow_sign_inconsistent", "communication_constraints_violation",
    "power_limit_violation", "joint_p2p_insufficient_torque_for_planning", "tau_j_range_violation",
    "instability_detected",
]

@dataclass
class Errors(IdlStruct, typename="franka_msgs::msg::dds_::Errors_"):
    joint_position_limits_violation: bool
    cartesian_position_limits_violation: bool
    self_collision_avoidance_violation: bool
    joint_velocity_violation: bool
    cartesian_velocity_violation: bool
    force_control_safety_violation: bool
    joint_reflex: bool
    cartesian_reflex: bool
    max_goal_pose_deviation_violation: bool
    max_path_pose_deviation_violation: bool
    cartesian_velocity_profile_safety_violation: bool
    joint_position_motion_generator_start_pose_invalid: bool
    joint_motion_generator_position_limits_violation: bool
    joint_motion_generator_velocity_limits_violation: bool
    joint_motion_generator_velocity_discontinuity: bool
    joint_motion_generator_acceleration_discontinuity: bool
    cartesian_position_motion_generator_start_pose_invalid: bool
    cartesian_motion_generator_elbow_limit_violation: bool
    cartesian_motion_generator_velocity_limits_violation: bool
    cartesian_motion_generator_velocity_discontinuity: bool
    cartesian_motion_generator_acceleration_discontinuity: bool
    cartesian_motion_generator_elbow_sign_inconsistent: bool
    cartesian_motion_generator_start_elbow_invalid: bool
    cartesian_motion_generator_joint_position_limits_violation: bool
    cartesian_motion_generator_joint_velocity_limits_violation: bool
    cartesian_motion_generator_joint_velocity_discontinuity: bool
    cartesian_motion_generator_joint_acceleration_discontinuity: bool
    cartesian_position_motion_generator_invalid_frame: bool
    force_controller_desired_force_tolerance_violation: bool
    controller_torque_discontinuity: bool
    start_elbow_sign_inconsistent: bool
    communication_constraints_violation: bool
    power_limit_violation: bool
    joint_p2p_insufficient_torque_for_planning: bool
    tau_j_range_violation: bool
    instability_detected: bool


@dataclass
class FrankaRobotState(IdlStruct, typename="franka_msgs::msg::dds_::FrankaRobotState_"):
    header: Header
    collision_indicators: CollisionIndicators
    measured_joint_state: JointState
    desired_joint_state: JointState
    measured_joint_motor_state: JointState
    ddq_d: array[float64, 7]
    dtau_j: array[float64, 7]
    tau_ext_hat_filtered: JointState
    elbow: Elbow
    k_f_ext_hat_k: WrenchStamped
    o_f_ext_hat_k: WrenchStamped
    inertia_ee: InertiaStamped
    inertia_load: InertiaStamped
    inertia_total: InertiaStamped
    o_t_ee: PoseStamped
    o_t_ee_d: PoseStamped
    o_t_ee_c: PoseStamped
    f_t_ee: PoseStamped
    ee_t_k: PoseStamped
    o_dp_ee_d: TwistStamped
    o_dp_ee_c: TwistStamped
    o_ddp_ee_c: AccelStamped
    time: float64
    control_command_success_rate: float64
    robot_mode: uint8
    current_errors: Errors
    last_motion_errors: Errors


def _joint_state(frame):
    return JointState(header=header(frame), name=[], position=[], velocity=[], effort=[])


def _wrench(frame):
    z = Vector3(x=0.0, y=0.0, z=0.0)
    return WrenchStamped(header=header(frame), wrench=Wrench(force=z, torque=z))


def _inertia(frame):
    z = Vector3(x=0.0, y=0.0, z=0.0)
    return InertiaStamped(header=header(frame), inertia=Inertia(m=0.7, com=z, ixx=0.0, ixy=0.0, ixz=0.0, iyy=0.0, iyz=0.0, izz=0.0))


def franka_robot_state(mode, errors=(), base="fr3_link0", ee="fr3_hand_tcp", pos=(0.45, 0.0, 0.30)):
    """A FrankaRobotState in `mode` (0..6) with the named current errors set."""
    z = Vector3(x=0.0, y=0.0, z=0.0)
    pose = lambda frame, p=(0.0, 0.0, 0.0): pose_stamped(p, (0.0, 0.0, 0.0, 1.0), frame)
    twist = TwistStamped(header=header(base), twist=Twist(linear=z, angular=z))
    flags = {n: n in errors for n in ERRORS}
    return FrankaRobotState(
        header=header(base),
        collision_indicators=CollisionIndicators(
            is_cartesian_linear_collision=z, is_cartesian_angular_collision=z,
            is_cartesian_linear_contact=z, is_cartesian_angular_contact=z,
            is_joint_collision=[0.0] * 7, is_joint_contact=[0.0] * 7),
        measured_joint_state=_joint_state(base), desired_joint_state=_joint_state(base),
        measured_joint_motor_state=_joint_state(base), ddq_d=[0.0] * 7, dtau_j=[0.0] * 7,
        tau_ext_hat_filtered=_joint_state(base),
        elbow=Elbow(position=[0.0, 0.0], desired_position=[0.0, 0.0], commanded_position=[0.0, 0.0],
                    commanded_velocity=[0.0, 0.0], commanded_acceleration=[0.0, 0.0]),
        k_f_ext_hat_k=_wrench(ee), o_f_ext_hat_k=_wrench(base),
        inertia_ee=_inertia(ee), inertia_load=_inertia(ee), inertia_total=_inertia(ee),
        o_t_ee=pose(base, pos), o_t_ee_d=pose(base, pos), o_t_ee_c=pose(base, pos),
        f_t_ee=pose("fr3_link8"), ee_t_k=pose(ee),
        o_dp_ee_d=twist, o_dp_ee_c=twist,
        o_ddp_ee_c=AccelStamped(header=header(base), accel=Accel(linear=z, angular=z)),
        time=0.0, control_command_success_rate=1.0, robot_mode=mode,
        current_errors=Errors(**flags), last_motion_errors=Errors(**{n: False for n in ERRORS}),
    )
