<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for every Par4 process (set by par4_runtime.ros_env).
  The default shared-memory segment (about 0.5 MB) holds about one 640x480 mono8 image, so image
  streams at 200 Hz and more lose messages with it; a 32 MB segment removed the losses. 128 MB: a
  publisher's segment also holds the images its subscribers have not taken yet, and 32 MB (about
  100 images) filled while the recorder caught up at start-up, stopping the simulator for 0.1-0.35 s
  in 3 of 4 realtime runs (0 of 5 with 128 MB). The pages are only used as needed.
  UDPv4 stays enabled for tools in other containers or hosts.
  A listening port of 4096 messages (Fast DDS: 512): a starved process's port holds 3-4 s of a
  100 Hz loop's messages (about 1000 a second reach the recorder) where 512 overflowed in half a
  second and the writers' histories could not resend them all; the recorder's queue of 1000 per
  topic then holds them (recorder_params.queue_depth).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>par4_shm</transport_id>
        <type>SHM</type>
        <segment_size>134217728</segment_size>
        <port_queue_capacity>4096</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>par4_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="par4_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>par4_shm</transport_id>
          <transport_id>par4_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <!-- Participant announcements every 0.5 s (Fast DDS: 3 s): a process that joins
                 while the others run is matched within about 0.5 s, so a realtime bag holds a
                 late node's topics from its first half second. -->
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
            <!-- A participant not heard for 3 s (Fast DDS: 20 s) is dropped. Until then the others
                 keep writing to a killed process's shared-memory port and test it for a zombie,
                 which takes its lock: a node restarted on that port within that time can fail to
                 open it and is never heard. Any message from a participant renews its lease. -->
            <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
