"""The shipped RViz config (auv_bringup/rviz/mission.rviz), checked statically (rviz2 cannot run here).

It must parse as the YAML RViz 2 reads, use only class names that rviz_default_plugins of Jazzy
registers, name only contract topics (auv_msgs_py.topics) with the display type and a QoS that
matches each publisher, fix the frame to map_ned, send the goal tool's goals on the contract's
goal_pose, and turn the camera over ("Invert Z Axis") so NED depth is drawn downwards.
"""

from pathlib import Path

import pytest
import yaml

from auv_msgs_py import frames, topics

RVIZ = Path(__file__).resolve().parents[1] / 'src' / 'auv_bringup' / 'rviz' / 'mission.rviz'

# Class names registered by rviz_default_plugins / rviz_common in Jazzy (ros2/rviz tag 14.1.5:
# rviz_default_plugins/plugins_description.xml, rviz_common's panels and rviz_common/default.rviz).
DISPLAYS = {'AccelStamped', 'Axes', 'Camera', 'DepthCloud', 'CameraInfo', 'Effort', 'Grid', 'GridCells',
            'FluidPressure', 'Illuminance', 'Image', 'InteractiveMarkers', 'LaserScan', 'Map', 'PointCloud',
            'PointCloud2', 'Polygon', 'Pose', 'PoseWithCovariance', 'Range', 'RelativeHumidity', 'RobotModel',
            'Temperature', 'TF', 'TwistStamped', 'Marker', 'MarkerArray', 'Odometry', 'PoseArray', 'Path',
            'PointStamped', 'Wrench'}
TOOLS = {'MoveCamera', 'PublishPoint', 'Select', 'SetGoal', 'Measure', 'FocusCamera', 'SetInitialPose', 'Interact'}
VIEWS = {'FPS', 'Orbit', 'TopDownOrtho', 'XYOrbit', 'ThirdPersonFollower'}
PANELS = {'rviz_common/Displays', 'rviz_common/Selection', 'rviz_common/Tool Properties', 'rviz_common/Views',
          'rviz_common/Time'}
# The message type each display subscribes to (rviz_default_plugins' RosTopicDisplay<...>).
DISPLAY_TYPES = {'Odometry': 'nav_msgs/msg/Odometry', 'Path': 'nav_msgs/msg/Path',
                 'MarkerArray': 'visualization_msgs/msg/MarkerArray', 'Pose': 'geometry_msgs/msg/PoseStamped'}
WANTED = {'Odometry': 'odom', 'Path': 'planner/path', 'MarkerArray': 'planner/markers', 'Pose': 'planner/pose_ref'}


@pytest.fixture(scope='module')
def config():
    return yaml.safe_load(RVIZ.read_text(encoding='utf-8'))


def _plugin(cls: str, allowed: set[str]) -> str:
    pkg, _, name = cls.partition('/')
    assert pkg == 'rviz_default_plugins' and name in allowed, cls
    return name


def _topics(node, path=''):
    """Every ``Topic`` entry in the config: (where, value, qos dict)."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key == 'Topic':
                yield path, (value['Value'] if isinstance(value, dict) else value), value
            else:
                yield from _topics(value, f'{path}/{key}')
    elif isinstance(node, list):
        for i, item in enumerate(node):
            yield from _topics(item, f'{path}[{i}]')


def _contract(name: str) -> topics.Topic:
    """The contract topic of an absolute name in the config (relative contract names live in ``/``)."""
    assert name.startswith('/'), name
    return topics.by_name(name if name in (topics.CLOCK.name, topics.DIAGNOSTICS.name) else name[1:])


def _check_qos(where, qos: dict, topic: topics.Topic) -> None:
    """A subscriber's QoS must be compatible with the contract's publisher (reliable and transient local ask
    for a publisher that offers them)."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    assert isinstance(qos, dict), f'{where}: QoS of {topic.name} not spelled out'
    if qos['Reliability Policy'] == 'Reliable':
        assert topic.qos.reliability == ReliabilityPolicy.RELIABLE, where
    if qos['Durability Policy'] == 'Transient Local':
        assert topic.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL, where
    assert qos['History Policy'] == 'Keep Last' and int(qos['Depth']) >= 1, where


def test_it_parses_and_uses_only_jazzy_class_names(config):
    assert {p['Class'] for p in config['Panels']} <= PANELS
    vm = config['Visualization Manager']
    for d in vm['Displays']:
        _plugin(d['Class'], DISPLAYS)
    for t in vm['Tools']:
        _plugin(t['Class'], TOOLS)
    assert _plugin(vm['Views']['Current']['Class'], VIEWS) == 'Orbit'
    assert vm['Transformation']['Current']['Class'] == 'rviz_default_plugins/TF'


def test_fixed_frame_is_map_ned_and_the_view_is_turned_over(config):
    vm = config['Visualization Manager']
    assert vm['Global Options']['Fixed Frame'] == frames.WORLD_FRAME_ID == 'map_ned'
    view = vm['Views']['Current']
    # NED: +z is down; RViz draws the fixed frame's +z up unless the camera is inverted
    assert view['Invert Z Axis'] is True and view['Target Frame'] == '<Fixed Frame>'


def test_displays_show_the_contract_topics_with_their_types_and_qos(config):
    shown = {}
    for d in config['Visualization Manager']['Displays']:
        kind = _plugin(d['Class'], DISPLAYS)
        if 'Topic' not in d:
            continue
        topic = _contract(d['Topic']['Value'])
        assert topic.type_name == DISPLAY_TYPES[kind], (kind, topic.name)
        _check_qos(d['Name'], d['Topic'], topic)
        assert d['Enabled'] is True
        shown[kind] = topic.name
    assert shown == WANTED


def test_the_goal_tool_publishes_the_contracts_goal_pose(config):
    tools = {_plugin(t['Class'], TOOLS): t for t in config['Visualization Manager']['Tools']}
    goal = tools['SetGoal']['Topic']
    assert _contract(goal['Value']) is topics.GOAL_POSE and goal['Value'] == '/goal_pose'
    assert goal['Reliability Policy'] == 'Reliable'          # planner_node subscribes reliable
    assert 'SetInitialPose' not in tools and 'PublishPoint' not in tools    # no topics outside the contract


def test_it_names_no_topic_outside_the_contract(config):
    found = list(_topics(config))
    assert len(found) == 5
    for where, name, _ in found:
        assert _contract(name).name.lstrip('/') == name.lstrip('/'), where    # UnknownTopicError otherwise
