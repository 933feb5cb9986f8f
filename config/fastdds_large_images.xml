<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of sphstereo_ros for large images between processes on one host.

  Stock Fast DDS gives each participant a 0.5 MB shared-memory segment. A 640 x 640
  bgr8 image (1.2 MB) or a 1024 x 1024 rgb8 fisheye image (3 MB) does not fit, so it
  goes over UDP on the loopback in about 20 fragments per image, and a best-effort
  (sensor-data QoS) subscriber loses every image of which one fragment is lost.
  This profile gives the shared-memory transport a 32 MB segment (room for about ten
  3 MB images in flight) and keeps UDPv4, so that discovery and peers on other hosts
  still work.

  Use (ROS 2 Jazzy, Fast DDS 2.14, which reads FASTRTPS_DEFAULT_PROFILES_FILE; Fast DDS
  3 reads FASTDDS_DEFAULT_PROFILES_FILE; setting both is harmless):
    export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
    export FASTRTPS_DEFAULT_PROFILES_FILE=<share/sphstereo_ros>/config/fastdds_large_images.xml
    export FASTDDS_DEFAULT_PROFILES_FILE=$FASTRTPS_DEFAULT_PROFILES_FILE
  in every process that publishes or subscribes the images. See docs/node.md,
  "Large images over DDS".
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sphstereo_shm_32mb</transport_id>
        <type>SHM</type>
        <!-- bytes: 32 MiB -->
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>sphstereo_udpv4</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sphstereo_large_images" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sphstereo_shm_32mb</transport_id>
          <transport_id>sphstereo_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
