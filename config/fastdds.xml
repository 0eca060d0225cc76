<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the package's nodes (ilc_ros/ros/dds.py: ilc_ros.ros.node.run applies
     it before rclpy starts, unless FASTRTPS_DEFAULT_PROFILES_FILE or
     FASTDDS_DEFAULT_PROFILES_FILE names another file, another RMW is chosen, or
     ILC_ROS_DDS_PROFILE=none; the nodes that send messages
     over 512 KB apply fastdds_large_messages.xml, which holds this and a larger segment).

     Why: a reliable reader asks for a message it missed only when the writer's heartbeat tells
     it what was sent, and Fast DDS's default heartbeat period is 3 s. In lockstep nothing else
     follows a lost sample, command, reference or verdict (the other side waits for it), so one
     message dropped (a receiving port's queue full while its process was not scheduled, under
     a flood of other traffic) stalled the loop for 3 s, and the plant's 2 s command_timeout
     aborted the trial. With a 100 ms heartbeat the repair overlaps the reader's catching up
     (test/ros/test_dds_repair.py: all of 1000 messages 0.17-0.34 s after the reader went on,
     against 2.6-5.8 s with the 3 s default). A writer sends heartbeats only while a reader has not
     acknowledged a message: an idle writer sends none. Transports are Fast DDS's defaults. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="ilc_ros_writers" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
