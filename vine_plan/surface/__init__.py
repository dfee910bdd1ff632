"""Real object surfaces (issue 26): meshes and point clouds read, the object solid fitted to them,
and grasps checked against them (:mod:`.read`, :mod:`.fit`, :mod:`.check`)."""
