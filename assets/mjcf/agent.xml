<!-- One planar agent: slide x/y joints, a frictionless sphere, one force motor per axis (gear 1).
     The builder sets the sphere radius, mass, colour and the motors' ctrlrange. -->
<mujoco model="agent">
  <worldbody>
    <body name="body">
      <joint name="x" type="slide" axis="1 0 0" damping="0" armature="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0" armature="0"/>
      <geom name="geom" type="sphere" size="0.1" mass="1" condim="1" contype="1" conaffinity="1"
            rgba="0.2 0.4 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="fy" joint="y" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
