"""An example ROS 2 node around `npfield_wb.Controller` (run: `python -m npfield_wb.ros.node`).

It needs a ROS 2 installation (rclpy and the standard message packages), which this package
does not depend on: rclpy is imported only when the node runs, and the suite does not run it
(ROS cannot be installed where the suite runs; the adapters it calls are tested). What it does,
at 10 Hz:

- subscribes `map` (`nav_msgs/OccupancyGrid`, latched): the first map builds the controller;
  later ones are map updates (`Controller.update_map`);
- subscribes `odom` (`nav_msgs/Odometry`): the base pose and forward speed, taken as the
  pose in the map frame (a real stack would look up the map -> base_link transform);
- subscribes `goal_pose` (`geometry_msgs/PoseStamped`): plans the global path from where the
  robot is;
- subscribes `joint_states` (`sensor_msgs/JointState`): the UR5's six joints, in the robot's
  joint order, as the carried arm configuration;
- publishes `cmd_vel` (`geometry_msgs/Twist`) from each `Command`, `footprint`
  (`geometry_msgs/PolygonStamped`, for Nav2's costmaps) whenever the arm changes, and logs
  the command's status.

Parameters: `potential` (`npfield` or `grid`, default `npfield`), `rate_hz` (10.0).
"""

from __future__ import annotations

import math

import numpy as np

from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.control.controller import Controller
from npfield_wb.errors import NPFieldError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.mpc.provider_factory import make_provider
from npfield_wb.ros.footprint_polygon import footprint_points
from npfield_wb.ros.occupancy_grid import grid_from_message
from npfield_wb.ros.twist import twist_message

ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


def yaw_of(orientation) -> float:
    """Yaw (radians) of a `geometry_msgs/Quaternion`-shaped orientation."""
    x, y, z, w = orientation.x, orientation.y, orientation.z, orientation.w
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def arm_from_joint_state(names, positions) -> np.ndarray | None:
    """`(6,)` radians of the UR5's joints from a `JointState`'s names and positions (names
    may carry a prefix, as `ur5_shoulder_pan_joint`); None while any is missing."""
    found = {}
    for name, value in zip(names, positions, strict=True):
        for joint in ARM_JOINTS:
            if name.endswith(joint):
                found[joint] = float(value)
    if len(found) < len(ARM_JOINTS):
        return None
    return np.array([found[j] for j in ARM_JOINTS])


def main() -> None:
    try:
        import rclpy
        from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped, Twist
        from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from sensor_msgs.msg import JointState
    except ImportError as error:
        raise SystemExit(f"the example node needs ROS 2 (rclpy): {error}") from None

    class ControllerNode(Node):
        def __init__(self):
            super().__init__("npfield_wb_controller")
            self.potential = self.declare_parameter("potential", "npfield").value
            rate = float(self.declare_parameter("rate_hz", 10.0).value)
            self.robot = WholeBodyRobot()
            self.controller = None
            self.pose = self.v = self.arm = None
            self.goal = None
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.create_subscription(OccupancyGridMsg, "map", self.on_map, latched)
            self.create_subscription(Odometry, "odom", self.on_odom, 10)
            self.create_subscription(PoseStamped, "goal_pose", self.on_goal, 10)
            self.create_subscription(JointState, "joint_states", self.on_joints, 10)
            self.cmd_vel = self.create_publisher(Twist, "cmd_vel", 10)
            self.footprint = self.create_publisher(PolygonStamped, "footprint", latched)
            self.create_timer(1.0 / rate, self.tick)

        def now(self) -> float:
            return self.get_clock().now().nanoseconds * 1e-9

        def on_map(self, message):
            grid = grid_from_message(message)
            if self.controller is None:
                q = self.arm if self.arm is not None else np.zeros(6)
                provider = make_provider(self.potential, self.robot, grid, q[None])
                self.controller = Controller(grid, self.robot, provider)
            elif self.pose is not None:
                self.controller.update_map(grid, self.pose, self.now())

        def on_odom(self, message):
            pose = message.pose.pose
            self.pose = np.array([pose.position.x, pose.position.y, yaw_of(pose.orientation)])
            self.v = float(message.twist.twist.linear.x)

        def on_joints(self, message):
            q = arm_from_joint_state(message.name, message.position)
            if q is None or (self.arm is not None and np.allclose(q, self.arm, atol=1e-3)):
                return
            self.arm = q
            if self.controller is not None:
                self.controller.set_arm(ArmSchedule.constant(q))
            polygon = PolygonStamped()
            polygon.header.frame_id = "base_link"
            for x, y in footprint_points(self.robot, q):
                polygon.polygon.points.append(Point32(x=float(x), y=float(y), z=0.0))
            self.footprint.publish(polygon)

        def on_goal(self, message):
            if self.controller is None or self.pose is None or self.arm is None:
                self.get_logger().warn("goal ignored: no map, odometry or joint state yet")
                return
            p = message.pose
            self.goal = np.array([p.position.x, p.position.y, yaw_of(p.orientation)])
            try:
                self.controller.set_arm(ArmSchedule.constant(self.arm))
                self.controller.set_goal(self.goal, self.pose)
            except NPFieldError as error:
                self.get_logger().error(str(error))
                self.goal = None

        def tick(self):
            if self.controller is None or self.goal is None or self.pose is None:
                return
            command = self.controller.step(self.pose, self.v, self.now())
            twist = Twist()
            fields = twist_message(command.v, command.omega)
            twist.linear.x, twist.angular.z = fields["linear"]["x"], fields["angular"]["z"]
            self.cmd_vel.publish(twist)
            if command.status != "ok":
                self.get_logger().info(f"controller: {command.status}")
            if command.status in ("reached", "stalled"):
                self.goal = None

    rclpy.init()
    node = ControllerNode()
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
