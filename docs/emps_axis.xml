<!-- A small robot file for the README's `diffsim export --into` example: the EMPS
     positioning axis (recordings/emps.mcap) as a user might model it before identifying it,
     a 30 kg carriage on a horizontal slide driven by a direct-drive motor. -->
<mujoco model="emps_axis">
  <compiler angle="radian"/>
  <option timestep="0.0001" integrator="implicitfast"/>
  <worldbody>
    <geom name="rail" type="box" size="0.2 0.03 0.01" pos="0.12 0 -0.05"/>
    <body name="carriage">
      <joint name="carriage" type="slide" axis="1 0 0" range="-0.01 0.26"/>
      <inertial pos="0 0 0" mass="30" diaginertia="0.2 0.2 0.2"/>
      <geom name="block" type="box" size="0.04 0.04 0.03" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="carriage_motor" joint="carriage" gear="1"/>
  </actuator>
</mujoco>
