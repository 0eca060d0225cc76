"""Any arm: the joint-space learning controller on the user's own robot, trajectory and engine.

A fixed-base serial arm from a URDF (a file, the ``robot_description`` text, or a bundled
robot), a trajectory (a JointTrajectory YAML, a recorded demonstration, or a named one),
Pinocchio or MuJoCo physics, and the house's joint-space controller with every law (``kuc``,
``norm_optimal``, ``pd_q``) on the same trial protocol, recorder, analysis and sweep as every
system. ``ilc_experiment arm --robot puma560 --trajectory kuc1991`` with kuc1991's gains is
the kuc1991 experiment (payload aside).
"""

from ilc_ros.systems.base import NodeSpec, SystemSpec, TopicSpec

_P = 'ilc_ros.systems.arm'

SYSTEM = SystemSpec(
    name='arm',
    title='Any arm: joint-space ILC on a URDF robot (Pinocchio or MuJoCo)',
    nodes=(
        NodeSpec('plant', 'arm_plant', f'{_P}.nodes.plant:main', f'{_P}.params:PLANT_PARAMS',
                 description='the robot of a URDF simulated with Pinocchio or MuJoCo (RK4, '
                 'limits enforced)'),
        NodeSpec('controller', 'arm_controller', f'{_P}.nodes.controller:main',
                 f'{_P}.params:CONTROLLER_PARAMS',
                 description='PD feedback plus the learned feedforward (kuc, norm_optimal, '
                 'pd_q), gains sized from the model'),
    ),
    topics=(
        TopicSpec('robot_description', 'std_msgs/msg/String', 'latched', 'plant',
                  'the URDF of the robot, as robot_state_publisher publishes it'),
        TopicSpec('joint_states', 'sensor_msgs/msg/JointState', 'stream', 'plant',
                  'the controlled joints (URDF names): position, velocity, effort = the '
                  'torque applied over the previous sample, after limits; stamp = sim time'),
        TopicSpec('joint_commands', 'sensor_msgs/msg/JointState', 'stream', 'controller',
                  'effort = commanded torque T_e + H, stamped with the sample it answers'),
        TopicSpec('effort_controller/commands', 'std_msgs/msg/Float64MultiArray', 'stream',
                  'controller', 'the same torques in the ros2_control forward-command form '
                  '(interface ros2_control: the commands to the robot)', optional=True),
        TopicSpec('joint_trajectory_controller/joint_trajectory',
                  'trajectory_msgs/msg/JointTrajectory', 'reference', 'controller',
                  'interface jtc: the trajectory of each trial and homing', optional=True),
        TopicSpec('ilc/grid_states', 'sensor_msgs/msg/JointState', 'stream', 'controller',
                  'interface ros2_control/jtc: the robot states interpolated onto the trial '
                  'grid (what is learned from), stamped with their grid times', optional=True),
    ),
    sample_topic='joint_states',
    command_topic='joint_commands',
    grid_topic='ilc/grid_states',
    batch=f'{_P}.core.batch:run',
    batch_many=f'{_P}.core.batch:run_many',
    validate=f'{_P}.core.setup:validate',
    analysis=f'{_P}.analysis',
    cli=f'{_P}.cli',
    cores=('ilc_ros.core.joint_space.controller:JointLearningController',),
    memories=('ilc_ros.core.joint_space.memory:LearningMemory',),
)
