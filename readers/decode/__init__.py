"""Message decoders: bulk numpy decoding of ROS 2 CDR / ROS 1 pose types
(:mod:`readers.decode.ros`, on :mod:`readers.decode.vector`), point clouds
(:mod:`readers.decode.points`), foxglove JSON / protobuf (:mod:`readers.decode.foxglove`)."""
