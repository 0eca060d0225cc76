"""Robot descriptions shipped with the package: ``planar3.urdf`` and the PUMA 560 URDF writers."""
