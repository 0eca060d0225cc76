"""Kuc, Nam and Lee (1991): PD feedback plus a learned feedforward torque on a PUMA 560.

``H^{i+1} = H^i + beta T_e^i`` on the first three links of a simulated PUMA 560 (Table I),
with torque limits, a 5 kg payload from trial 51, RK4 at 5 ms.
"""

from ilc_ros.systems.base import NodeSpec, SystemSpec, TopicSpec

_P = 'ilc_ros.systems.kuc1991'

SYSTEM = SystemSpec(
    name='kuc1991',
    title='Kuc, Nam, Lee (1991): iterative learning control of a PUMA 560 (joints 1-3)',
    nodes=(
        NodeSpec('plant', 'kuc1991_plant', f'{_P}.nodes.plant:main', f'{_P}.params:PLANT_PARAMS',
                 description='simulated PUMA 560 joints 1-3 (Pinocchio, RK4, torque limits)'),
        NodeSpec('controller', 'kuc1991_controller', f'{_P}.nodes.controller:main',
                 f'{_P}.params:CONTROLLER_PARAMS',
                 description="PD feedback plus the learned feedforward H (the paper's law)"),
    ),
    topics=(
        TopicSpec('robot_description', 'std_msgs/msg/String', 'latched', 'plant',
                  'the URDF of the arm (PUMA 560 joints 1-3), as robot_state_publisher '
                  'publishes it: with joint_states, the TF of the arm'),
        TopicSpec('joint_states', 'sensor_msgs/msg/JointState', 'stream', 'plant',
                  'joint1..3 position (rad), velocity (rad/s), effort = torque applied over '
                  'the previous sample (N m); stamp = sim time of the sample'),
        TopicSpec('joint_commands', 'sensor_msgs/msg/JointState', 'stream', 'controller',
                  'effort = commanded torque T_e + H (N m), stamped with the sample it answers'),
        TopicSpec('effort_controller/commands', 'std_msgs/msg/Float64MultiArray', 'stream',
                  'controller', 'the same torques in the ros2_control forward-command form',
                  optional=True),
    ),
    sample_topic='joint_states',
    command_topic='joint_commands',
    batch=f'{_P}.core.batch:run',
    batch_many=f'{_P}.core.batch:run_many',
    analysis=f'{_P}.analysis',
    cli=f'{_P}.cli',
    cores=('ilc_ros.core.joint_space.controller:JointLearningController',),
    memories=('ilc_ros.core.joint_space.memory:LearningMemory',),
)
