"""A toy fifth system that lives only in the test tree: a pendulum learning a swing by PD-type ILC.

It is what "a new system is its folder plus one registry line" means: this package and the
line ``ILC_ROS_SYSTEMS=toy_pendulum=toysys:SYSTEM`` (the test tree on PYTHONPATH). It has no
config file and no launch file of its own, declares only its own two topics (the spec adds the
trial protocol's), and uses only the shared pieces: the node bases, the trial router, the
parameter tables, the recorder, the bag reader.

The plant: ``m l^2 ddq + c dq + m g l sin(q) = u``, RK4, torque held over each sample. The
controller: ``u_i(k) = u_ff,i(k) + T_e(k)``, ``T_e = kp e + kd de``, and between trials
``u_ff,i+1(k) = u_ff,i(k) + beta T_e,i(k + 1)`` (PD-type ILC with a one-sample lead).
"""

from ilc_ros.systems.base import NodeSpec, SystemSpec, TopicSpec

_P = 'toysys'

SYSTEM = SystemSpec(
    name='toy_pendulum',
    title='Toy pendulum with PD-type ILC (test tree only)',
    nodes=(
        NodeSpec('plant', 'toy_pendulum_plant', f'{_P}.plant:main', f'{_P}.params:PLANT_PARAMS',
                 description='a damped pendulum, RK4'),
        NodeSpec('controller', 'toy_pendulum_controller', f'{_P}.controller:main',
                 f'{_P}.params:CONTROLLER_PARAMS', description='PD feedback plus PD-type ILC'),
    ),
    topics=(
        TopicSpec('joint_states', 'sensor_msgs/msg/JointState', 'stream', 'plant',
                  'angle (rad), rate (rad/s); stamp = sim time of the sample'),
        TopicSpec('joint_commands', 'sensor_msgs/msg/JointState', 'stream', 'controller',
                  'effort = torque (N m), stamped with the sample it answers'),
    ),
    sample_topic='joint_states',
    command_topic='joint_commands',
    batch=f'{_P}.core:run',
    analysis=f'{_P}.analysis',
    cli=f'{_P}.cli',
    cores=(f'{_P}.core:PdTypeIlc',),
    memories=(f'{_P}.core:ToyMemory',),
)
