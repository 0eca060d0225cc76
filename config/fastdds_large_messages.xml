<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the nodes that send messages larger than 512 KB: the camera route
     (jiang2002_plant publishing 640x480 bgr8 images, 921 KB each, to jiang2002_features on the
     same machine; its features and controller nodes keep it too) and every trial plant (at
     1 kHz a kuc1991 trial's reference on ilc/reference is 672 KB; tseng1991_scene's camera
     images). Those executables apply it themselves (ilc_ros/ros/dds.py; the other nodes apply
     config/fastdds.xml) unless FASTRTPS_DEFAULT_PROFILES_FILE (or
     FASTDDS_DEFAULT_PROFILES_FILE) names another file, another RMW is chosen, or
     ILC_ROS_DDS_PROFILE=none; elsewhere use FASTRTPS_DEFAULT_PROFILES_FILE=<this file>.

     Why: a writer's shared-memory transport copies every fragment it sends (at most 64 KB,
     the UDP transport's message size, so 15 per image) into one segment of its participant,
     512 KB by default. An image does not fit: allocating the later fragments recovers the
     oldest buffers that the reader has not started processing yet (Fast DDS invalidates them;
     the reader drops them), so fragments of the image and the small messages sent just before
     it are lost, and a reliable writer repairs them only at its next heartbeat (3 s by
     default): the lockstep plant times out. An 8 MB segment holds 8 frames in flight (in
     lockstep there is one); each process maps its segment whole, so three of them stay well
     inside a container's default 64 MB /dev/shm.
     With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps adds its own default SHM
     (512 KB) and UDP transports after these; the route holds with them too (measured: every
     trial complete, 10-20 % slower than with these two alone). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
      <maxMessageSize>4194304</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ilc_ros_large_messages" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <!-- Every writer: a heartbeat every 100 ms (Fast DDS default 3 s) while a reader has not
       acknowledged a message, so a lost one is repaired in a fraction of a second instead of stalling
       a lockstep loop past the plant's 2 s command_timeout (as in config/fastdds.xml). -->
  <data_writer profile_name="ilc_ros_writers" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
