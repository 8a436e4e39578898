<!-- One sliding door (two_door): a body on a slide joint with a frictionless box geom.
     The builder sets the joint axis (the door's open_axis), the box size and colour; the env sets
     the joint position kinematically (0 = closed, the door's length = open). The box collides
     with agents (contype bit 2 meets the agents' conaffinity) but not with walls, so an open
     door slides into the wall beside its gap. -->
<mujoco model="door">
  <worldbody>
    <body name="body">
      <joint name="slide" type="slide" axis="0 1 0" damping="0" armature="0"/>
      <geom name="geom" type="box" size="0.15 0.15 0.2" mass="1" condim="1" contype="2"
            conaffinity="2" rgba="0.85 0.15 0.15 1"/>
    </body>
  </worldbody>
</mujoco>
