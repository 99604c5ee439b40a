<?xml version="1.0" encoding="UTF-8"?>
<!-- Faster, more reliable discovery between processes on one machine (ros2-from-pip.md: with the
     defaults about one start in five takes 3 s to discover its peers). Used by vsa_demo for the
     processes it starts; set FASTRTPS_DEFAULT_PROFILES_FILE to this file to use it elsewhere. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="vsa_ros_fast_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period>
              <sec>0</sec>
              <nanosec>50000000</nanosec>
            </period>
          </initialAnnouncements>
          <leaseDuration>
            <sec>5</sec>
            <nanosec>0</nanosec>
          </leaseDuration>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
