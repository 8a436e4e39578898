<!-- One planar agent with a heading (two_door): slide x/y joints, a yaw hinge, a frictionless
     sphere, force motors on x/y (the env writes the forward force along the heading into them)
     and a torque motor on the yaw hinge. The sphere also collides with doors (conaffinity bit 2).
     A non-colliding "nose" site marks the heading (+x of the body frame). The builder sets the
     sphere radius, mass, colour, the force motors' ctrlrange and the torque motor's ctrlrange. -->
<mujoco model="agent_yaw">
  <worldbody>
    <body name="body">
      <joint name="x" type="slide" axis="1 0 0" damping="0" armature="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0" armature="0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0" armature="0"/>
      <geom name="geom" type="sphere" size="0.1" mass="1" condim="1" contype="1" conaffinity="3"
            rgba="0.2 0.4 0.9 1"/>
      <site name="nose" type="box" size="0.03 0.015 0.015" pos="0.09 0 0.06" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="fy" joint="y" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="tau" joint="yaw" gear="1" ctrlrange="-0.03 0.03" ctrllimited="true"/>
  </actuator>
</mujoco>
