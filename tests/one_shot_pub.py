"""``ros2 topic pub --once`` of ros2cli 0.32.2 (Jazzy), which cannot be installed here (TOOLCHAIN.md), for
the tests: ``python tests/one_shot_pub.py X Y Z [--qos-durability transient_local] [--keep-alive S]``.

What ros2topic's ``pub`` verb does with ``--once`` (ros2topic/verb/pub.py): a fresh process and node, a
publisher with the ``default`` QoS profile (reliable, volatile, keep last 10) unless ``--qos-durability``
overrides it, wait until at least ``-w`` (1 with ``--once``) subscriptions match, publish the message once,
sleep ``--keep-alive`` (0.1 s) and exit.  The message is the README's goal command
(docs/ROS_INSTALL.md) with the position given.
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('xyz', type=float, nargs=3)
    ap.add_argument('--qos-durability', choices=('volatile', 'transient_local'), default=None)
    ap.add_argument('--keep-alive', type=float, default=0.1)
    ap.add_argument('-w', '--wait-matching-subscriptions', type=int, default=1)
    ap.add_argument('--topic', default='/goal_pose')
    args = ap.parse_args(argv)

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import DurabilityPolicy, QoSPresetProfiles

    rclpy.init()
    node = rclpy.create_node('_ros2cli_pub')            # (ros2cli names its node _ros2cli_<pid>)
    qos = QoSPresetProfiles.get_from_short_key('default')
    if args.qos_durability == 'transient_local':
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    pub = node.create_publisher(PoseStamped, args.topic, qos)
    while pub.get_subscription_count() < args.wait_matching_subscriptions:
        time.sleep(0.1)
    msg = PoseStamped()
    msg.header.frame_id = 'map_ned'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = args.xyz
    msg.pose.orientation.z, msg.pose.orientation.w = 0.7071, 0.7071
    pub.publish(msg)
    time.sleep(args.keep_alive)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
