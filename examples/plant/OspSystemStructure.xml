<?xml version="1.0" encoding="utf-8"?>
<!-- The crushing circuit of examples/crushing_circuit.py for libcosim: feeder -> screen
     (Case 2) -> crusher, the feeder interlocked on the screen's stroke. Sources are file
     names: the example copies this file next to the FMUs it builds. Initial values repeat
     those of the fmpy run (crushing_circuit.SCREEN, FEEDER, CRUSHER). -->
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>0.001</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="feeder" source="Feeder.fmu">
      <InitialValues>
        <InitialValue variable="running_at_start"><Boolean value="false"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="screen" source="VibratingScreen.fmu">
      <InitialValues>
        <InitialValue variable="ore_mode"><Integer value="2"/></InitialValue>
        <InitialValue variable="dem_table"><String value="production_19mm"/></InitialValue>
        <!-- the feeder starts stopped: so do the screen's decks (its steady state at no feed) -->
        <InitialValue variable="feed_rate"><Real value="0.0"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="crusher" source="Crusher.fmu"/>
  </Simulators>
  <Connections>
    <VariableConnection>
      <Variable simulator="feeder" name="feed_rate"/>
      <Variable simulator="screen" name="feed_rate"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="screen" name="stroke_A"/>
      <Variable simulator="feeder" name="screen_stroke"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="screen" name="oversize_rate"/>
      <Variable simulator="crusher" name="feed_rate"/>
    </VariableConnection>
  </Connections>
</OspSystemStructure>
