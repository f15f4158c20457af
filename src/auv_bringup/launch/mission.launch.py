"""The paper's mission on a ROS 2 Jazzy install: planner, controller, simulator and the bag recorder.

    colcon build --base-paths src && source install/setup.bash
    ros2 launch auv_bringup mission.launch.py [scenario:=paper] [bag:=DIR] [real_time_factor:=1.0]

``scenario`` is a scenario name (the YAML files of ``auv_bringup/config/scenarios``:
``auv_bringup.scenarios.list_scenarios``) or a scenario YAML file.  Each node starts from its package
defaults, then ``auv_bringup/config/mission.yaml`` (sim time, lockstep, the sampled reference), then the
scenario's values as typed parameters (``auv_bringup.graph.scenario_parameters``: start, goal, planner
settings, every controller setting, plant and control steps, disturbances, seed).  The nodes and
parameter files are the ones of the table the ``auv-mission`` runners use (``auv_bringup.graph``);
``tests/test_launch.py`` checks this file against it.  ``bag`` is the recorder's output folder
('' = ``./bag_<UTC date>_<time>``); ``real_time_factor`` paces the sim (0, the default: as fast as the
lockstep allows; 1: real time, to watch it in RViz with ``auv_bringup/rviz/mission.rviz``).

The launch ends by itself with the run: the sim announces the end on ``sim/end`` and exits (its
``exit_at_end``), and the ``OnProcessExit`` handler below then shuts the launch down (SIGINT to the
others: every node stops cleanly, the recorder closes the bag), so ``ros2 launch`` exits 0.  A scenario
with ``duration: 0`` runs until Ctrl-C, which every node survives however often it comes.
"""

import os
import tempfile

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _mission_nodes(context):
    from auv_bringup.graph import scenario_parameters
    from auv_bringup.scenarios import load_scenario

    scenario = load_scenario(LaunchConfiguration('scenario').perform(context))
    mission = os.path.join(get_package_share_directory('auv_bringup'), 'config', 'mission.yaml')
    # Only a scenario with its own disturbance mapping needs a folder (for the sim's disturbances.yaml).
    out = tempfile.mkdtemp(prefix='auv_mission_') if isinstance(scenario.disturbances, dict) else None
    values = scenario_parameters(scenario, out)
    values['sim_node']['real_time_factor'] = float(LaunchConfiguration('real_time_factor').perform(context))
    bag = LaunchConfiguration('bag').perform(context)
    sim = Node(package='auv_sim', executable='sim_node', name='sim_node', output='screen',
               parameters=[mission, values['sim_node']])
    return [
        Node(package='auv_planner', executable='planner_node', name='planner_node', output='screen',
             parameters=[mission, values['planner_node']]),
        Node(package='auv_controller', executable='controller_node', name='controller_node', output='screen',
             parameters=[mission, values['controller_node']]),
        sim,
        Node(package='auv_msgs_py', executable='recorder_node', name='recorder_node', output='screen',
             parameters=[mission, {'output': bag}]),
        # the sim exits at the end of the run (or diverged): the launch ends with it
        RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[
            EmitEvent(event=Shutdown(reason='sim_node exited: the run ended'))])),
    ]


def generate_launch_description():
    from auv_bringup.scenarios import list_scenarios

    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='paper',
                              description=f'scenario name ({", ".join(list_scenarios())}) or a scenario YAML file'),
        DeclareLaunchArgument('bag', default_value='',
                              description="the recorder's bag folder ('' = ./bag_<UTC date>_<time>)"),
        DeclareLaunchArgument('real_time_factor', default_value='0.0',
                              description='pace of the sim: 0 = as fast as possible (lockstep), 1 = real time'),
        OpaqueFunction(function=_mission_nodes),
    ])
