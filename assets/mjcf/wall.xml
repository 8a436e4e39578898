<!-- One static wall: a frictionless box on the world body. The builder sets size and position. -->
<mujoco model="wall">
  <worldbody>
    <geom name="geom" type="box" size="0.5 0.05 0.2" condim="1" contype="1" conaffinity="1"
          rgba="0.35 0.35 0.38 1"/>
  </worldbody>
</mujoco>
