"""ROS-free core of the free-floating space manipulator (Walker and Wee, 1991).

Entry points (nothing here imports rclpy or message packages):

* :mod:`.model`: :class:`~.model.SpaceArmParams` (the example system, ``default(n_links)``,
  ``nominal()``), :func:`~.model.build_plant_model`, :func:`~.model.build_pinned_model`,
  attitude helpers (Z-Y-X Euler angles, quaternions ``(x, y, z, w)``).
* :mod:`.plant`: :class:`~.plant.SpaceArmPlant` (zero-order hold, RK4 on the manifold, torque
  and wheel speed limits; ``measurement()``, ``joint_state()``, ``imu()``, ``odometry()``).
* :mod:`.reduced`: :class:`~.reduced.SpaceArmControlModel`, the momentum-reduced model of the
  controllers (recursive passivity torque and ``Y^T s``, explicit regressor, inertia).
* :mod:`.controllers`: :class:`~.controllers.SpaceArmAdaptiveController` (``adaptive`` and, with
  ``adapt=False``, ``computed_torque``), :class:`~.controllers.SpaceArmIlcController`
  (``ilc``: the Kuc-Nam-Lee law reused), their gains and the Lyapunov monitor.
* :mod:`.trajectory`, :mod:`.metrics`, :mod:`.memory`, :mod:`.convergence`, :mod:`.batch`
  (:func:`~.batch.run_batch`), :mod:`.settings` (the ParamSpec tables).
"""
