<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy of one gt_twin unit (namespace /unit1): who may publish and
  subscribe which topic and call which service. Format: the SROS2 policy schema, version
  0.2.0 (sros2/policy/schemas/policy.xsd of ros2/sros2). Inside a profile a relative name
  is resolved in the profile's ns, "~/x" is <ns>/<node>/x, "/x" is absolute.

  One enclave per process: twin_node, calibrator_node, recorder_node, the plant bridge
  (whatever publishes the unit's plant data: a DCS gateway, or `ros2 bag play` in tests)
  and an operator (read-only, may trigger a recalibration). For another unit replace
  "unit1" throughout (docs/security.md). test/test_security.py starts the nodes, lists
  their endpoints and checks that each one is allowed here, and that the file follows the
  schema's structure.
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/gt_twin/unit1/twin">
      <profiles>
        <profile ns="/unit1" node="twin_node">
          <topics subscribe="ALLOW">
            <topic>plant/inputs</topic>
            <topic>plant/measurements</topic>
            <topic>calibrator/diagnosis</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>twin/measurements</topic>
            <topic>twin/residuals</topic>
            <topic>twin/state</topic>
            <topic>twin/correction</topic>
            <topic>twin/alarms</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>~/transition_event</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/relearn</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
            <service>~/change_state</service>
            <service>~/get_state</service>
            <service>~/get_available_states</service>
            <service>~/get_available_transitions</service>
            <service>~/get_transition_graph</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/gt_twin/unit1/calibrator">
      <profiles>
        <profile ns="/unit1" node="calibrator_node">
          <topics subscribe="ALLOW">
            <topic>twin/correction</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>calibrator/status</topic>
            <topic>calibrator/diagnosis</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>~/transition_event</topic>
          </topics>
          <services request="ALLOW">
            <service>twin_node/get_parameters</service>
            <service>twin_node/set_parameters_atomically</service>
          </services>
          <services reply="ALLOW">
            <service>~/recalibrate</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
            <service>~/change_state</service>
            <service>~/get_state</service>
            <service>~/get_available_states</service>
            <service>~/get_available_transitions</service>
            <service>~/get_transition_graph</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/gt_twin/unit1/recorder">
      <profiles>
        <profile ns="/unit1" node="recorder_node">
          <topics subscribe="ALLOW">
            <topic>plant/inputs</topic>
            <topic>plant/measurements</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/gt_twin/unit1/plant_bridge">
      <profiles>
        <profile ns="/unit1" node="plant_bridge">
          <topics publish="ALLOW">
            <topic>plant/inputs</topic>
            <topic>plant/measurements</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/gt_twin/unit1/operator">
      <profiles>
        <profile ns="/unit1" node="operator">
          <topics subscribe="ALLOW">
            <topic>twin/measurements</topic>
            <topic>twin/residuals</topic>
            <topic>twin/state</topic>
            <topic>twin/correction</topic>
            <topic>calibrator/status</topic>
            <topic>calibrator/diagnosis</topic>
            <topic>twin/alarms</topic>
            <topic>/diagnostics</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services request="ALLOW">
            <service>calibrator_node/recalibrate</service>
            <service>twin_node/relearn</service>
            <service>twin_node/get_parameters</service>
            <service>twin_node/list_parameters</service>
            <service>twin_node/describe_parameters</service>
            <service>calibrator_node/get_parameters</service>
            <service>calibrator_node/list_parameters</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
