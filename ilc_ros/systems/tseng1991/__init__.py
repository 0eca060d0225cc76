"""Tseng and Chen (1991): the laser-grid vision system, face orientation and depth per face.

A collimated beam through a plate of equally spaced lines projects two orthogonal families of
light sheets on a polyhedron; one camera image gives every lit face's plane (orientation from
the grid lines, depth from the pitch). Over ROS the scene renders one random pose of the object
per trial and the ``laser_grid`` node measures each image (it learns nothing: it has the
controller role only so that the shared experiment starts it and waits for its answers).

The public face (``__all__``): another system uses this one only through these names, the entry
points of :mod:`.core` (imported on first use, so reading the registry stays cheap), never
through ``core/`` or ``nodes/``. Teaching by showing (jiang2002's ``ilc_teach --laser-prior``)
measures its cube's prior with :func:`render_laser_image` and :func:`measure_prior`.
"""

from ilc_ros.core.lazy import lazy_exports
from ilc_ros.systems.base import NodeSpec, SystemSpec, TopicSpec

_P = 'ilc_ros.systems.tseng1991'

__all__ = ['calibrate_known_plane', 'calibrate_parallel', 'default_settings', 'extract_grid',
           'FaceEstimate', 'feature_point_prior', 'GridNotFound', 'GridProjector',
           'measure', 'measure_prior', 'measure_report', 'MeasureReport', 'merge_settings',
           'PointPrior', 'ProjectorCalibration', 'render_laser_image', 'ROUTES', 'run_batch',
           'SETTINGS', 'summarize', 'SYSTEM']
# Every name is the one :mod:`.core` exports (its ``__all__``), resolved through it.
__getattr__, __dir__ = lazy_exports(__name__, {
    name: f'{_P}.core' for name in __all__ if name != 'SYSTEM'})

SYSTEM = SystemSpec(
    name='tseng1991',
    title='Tseng, Chen (1991): laser-grid vision system, plane of every lit face',
    nodes=(
        NodeSpec('plant', 'tseng1991_scene', f'{_P}.nodes.scene:main',
                 f'{_P}.params:PLANT_PARAMS',
                 description='renders one random pose of the object per trial under the grid '
                 'projector (mono8 frames, camera info, ground truth)'),
        NodeSpec('controller', 'tseng1991_laser_grid', f'{_P}.nodes.laser_grid:main',
                 f'{_P}.params:CONTROLLER_PARAMS',
                 description='not a controller: measures the plane of every lit face in each '
                 'laser/image_raw frame (laser/faces, laser/markers)'),
    ),
    topics=(
        TopicSpec('laser/camera_info', 'sensor_msgs/msg/CameraInfo', 'latched', 'plant',
                  'the camera intrinsics (pinhole, no distortion)'),
        TopicSpec('laser/image_raw', 'sensor_msgs/msg/Image', 'images', 'plant',
                  'projector-lit mono8 frames, one per sample (t_f / dt + 1 per pose)'),
        TopicSpec('laser/ground_truth', 'geometry_msgs/msg/PoseArray', 'stream', 'plant',
                  'the eligible true faces of the frame: centroid of their lit grid points (m), '
                  'z axis = outward normal'),
        TopicSpec('laser/faces', 'geometry_msgs/msg/PoseArray', 'stream', 'controller',
                  'the faces found in the frame (its header): centroid of the grid points on '
                  'the estimated plane (m), z axis = normal towards the camera; empty: none'),
        TopicSpec('laser/markers', 'visualization_msgs/msg/MarkerArray', 'stream',
                  'controller', 'grid points on each estimated plane and its normal, for RViz'),
    ),
    sample_topic='laser/image_raw',
    command_topic='laser/faces',
    batch=f'{_P}.core.batch:run',
    analysis=f'{_P}.analysis',
    cli=f'{_P}.cli',
    ros_batch_rtol=1e-9,     # the same image bytes, intrinsics and axes: float64 rounding only
)
