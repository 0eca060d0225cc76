"""Jiang and Unbehauen (2002): visual servoing with iterative learning control.

Teaching by showing: a static camera records three corner points of a cube moved by a teacher;
the robot learns to replay them with a deadzone ILC law (positive-real kernel) and on-line
learning of the feature points' depths (Theorem 2, bounded scheme (27)).

The public face (``__all__``): another system uses this one only through these names (imported
on first use, so reading the registry stays cheap), never through ``core/`` or ``nodes/``. The
laser grid (tseng1991) takes the hand-set prior (28) of :class:`VisualIlcConfig` to compare its
measured prior with, and runs :class:`MarkerExtractor` on the cube's marker image.
"""

from ilc_ros.core.lazy import lazy_exports
from ilc_ros.systems.base import NodeSpec, SystemSpec, TopicSpec

_P = 'ilc_ros.systems.jiang2002'

__all__ = ['FeatureError', 'MarkerExtractor', 'run_visual_batch', 'SYSTEM', 'VisualExperiment',
           'VisualIlcConfig', 'VisualLearningController']
__getattr__, __dir__ = lazy_exports(__name__, {
    'FeatureError': f'{_P}.core.features',
    'MarkerExtractor': f'{_P}.core.features',
    'run_visual_batch': f'{_P}.core.batch',
    'VisualExperiment': f'{_P}.core.batch',
    'VisualIlcConfig': f'{_P}.core.law',
    'VisualLearningController': f'{_P}.core.law',
})

SYSTEM = SystemSpec(
    name='jiang2002',
    title='Jiang, Unbehauen (2002): visual servoing with iterative learning control',
    nodes=(
        NodeSpec('plant', 'jiang2002_plant', f'{_P}.nodes.plant:main',
                 f'{_P}.params:PLANT_PARAMS',
                 description='the tool holding the cube, seen by a static camera'),
        NodeSpec('controller', 'jiang2002_controller', f'{_P}.nodes.controller:main',
                 f'{_P}.params:CONTROLLER_PARAMS',
                 description='deadzone ILC with depth learning, twists in the camera frame'),
        NodeSpec('features', 'jiang2002_features', f'{_P}.nodes.features:main',
                 f'{_P}.params:EXTRACTOR_PARAMS', in_experiment=False,
                 description='OpenCV marker extraction: camera/image_raw -> camera/features'),
    ),
    topics=(
        TopicSpec('camera/camera_info', 'sensor_msgs/msg/CameraInfo', 'latched', 'plant',
                  'the intrinsics a reader needs to turn pixels into normalized coordinates'),
        TopicSpec('camera/features', 'geometry_msgs/msg/PolygonStamped', 'stream', 'plant',
                  'pixel u, v of P1, P2, P3 in x, y (or from jiang2002_features)'),
        TopicSpec('tool_pose', 'geometry_msgs/msg/PoseStamped', 'stream', 'plant',
                  'the tool frame in the camera frame (m, unit quaternion)'),
        TopicSpec('camera/image_raw', 'sensor_msgs/msg/Image', 'images', 'plant',
                  'rendered 640x480 bgr8 frames (publish_image)', optional=True),
        TopicSpec('joint_states', 'sensor_msgs/msg/JointState', 'stream', 'plant',
                  'joint1..6 of the carrying PUMA 560 (carrier puma560)', optional=True),
        TopicSpec('servo_node/delta_twist_cmds', 'geometry_msgs/msg/TwistStamped', 'stream',
                  'controller', 'twist [V, omega] of the tool in the camera frame (m/s, rad/s)'),
        TopicSpec('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'per_trial',
                  'features', 'markers the extractor could not find', optional=True),
    ),
    sample_topic='tool_pose',
    command_topic='servo_node/delta_twist_cmds',
    batch=f'{_P}.core.batch:run',
    analysis=f'{_P}.analysis',
    cli=f'{_P}.cli',
    extra_tools={'ilc_teach': f'{_P}.teach:main', 'ilc_visual_study': f'{_P}.study:main'},
    ros_batch_rtol=1e-6,     # the batch run rounds pixels to float32 like camera/features
    cores=(f'{_P}.core.law:VisualLearningController',),
    memories=(f'{_P}.core.memory:VisualMemory',),
)
