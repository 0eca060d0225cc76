"""A free-floating space manipulator with reaction wheels (after Walker and Wee, 1991).

A 400 kg satellite bus on a free-flyer joint, three reaction wheels holding its attitude, a
3-link arm of 3 m (n links from the parameters) carrying a 20 kg payload the controllers do not
know; zero gravity, no force or torque on the base, RK4 (Munthe-Kaas) at 5 ms. Three
controllers on the same plant (parameter ``controller`` of spacearm_controller): the
passivity-based adaptive law on the momentum-reduced model (``adaptive``), the same law with
adaptation off on the nominal, wrong parameters (``computed_torque``), and the Kuc-Nam-Lee
learning law of the PUMA system (``ilc``).
"""

from ilc_ros.systems.base import NodeSpec, SystemSpec, TopicSpec

_P = 'ilc_ros.systems.spacearm'

SYSTEM = SystemSpec(
    name='spacearm',
    title='Walker, Wee (1991): space manipulator with reaction wheels, passivity-based '
          'adaptive control vs computed torque vs ILC',
    nodes=(
        NodeSpec('plant', 'spacearm_plant', f'{_P}.nodes.plant:main', f'{_P}.params:PLANT_PARAMS',
                 description='free-floating base, three reaction wheels and an n-link arm '
                 '(Pinocchio, RK4, torque and wheel speed limits)'),
        NodeSpec('controller', 'spacearm_controller', f'{_P}.nodes.controller:main',
                 f'{_P}.params:CONTROLLER_PARAMS',
                 description='adaptive (passivity-based), computed_torque or ilc (Kuc-Nam-Lee) '
                 'on the arm joints and, through the wheels, the base attitude'),
    ),
    topics=(
        TopicSpec('joint_states', 'sensor_msgs/msg/JointState', 'stream', 'plant',
                  'arm_joint1..n, wheel_x, wheel_y, wheel_z: position (rad), velocity (rad/s, '
                  'wheels relative to the base), effort = torque applied over the previous '
                  'sample (N m); stamp = sim time of the sample'),
        TopicSpec('base/imu', 'sensor_msgs/msg/Imu', 'stream', 'plant',
                  'base attitude (quaternion, base_link to world) and body rate (rad/s, '
                  'base_link); no linear acceleration (covariance[0] = -1); same stamps'),
        TopicSpec('base/odom', 'nav_msgs/msg/Odometry', 'stream', 'plant',
                  'ground truth of the base for analysis: pose in world (m), twist in '
                  'base_link (m/s, rad/s); same stamps'),
        TopicSpec('joint_commands', 'sensor_msgs/msg/JointState', 'stream', 'controller',
                  'effort = commanded torque, arm joints then wheels (N m), stamped with the '
                  'sample it answers'),
    ),
    sample_topic='joint_states',
    command_topic='joint_commands',
    batch=f'{_P}.core.batch:run',
    analysis=f'{_P}.analysis',
    cli=f'{_P}.cli',
    extra_tools={'spacearm_compare': f'{_P}.compare:main'},
    cores=(f'{_P}.core.controllers:SpaceArmAdaptiveController',
           f'{_P}.core.controllers:SpaceArmIlcController'),
    memories=(f'{_P}.core.memory:AdaptiveMemory',
              'ilc_ros.core.joint_space.memory:LearningMemory'),
)
