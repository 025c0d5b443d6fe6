<?xml version="1.0" encoding="UTF-8" ?>
<!-- windcomp's Fast DDS participants (wind_node.live.graph.dds_environment): a participant
     announces itself every 0.5 s instead of Fast DDS's 3 s, so that a graph started (or
     restarted in flight) beside a running windcomp subscriber is matched within ~0.5 s, not at
     that subscriber's next 3-s announcement. Loaded only when no profile file of the user's is
     set. Lease duration: Fast DDS's default (20 s). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="windcomp_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
