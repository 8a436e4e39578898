<!-- A goal marker: a mocap body (its position is simulator state) with a non-colliding site. -->
<mujoco model="goal">
  <worldbody>
    <body name="body" mocap="true">
      <site name="site" type="cylinder" size="0.05 0.002" rgba="0.2 0.8 0.3 0.6"/>
    </body>
  </worldbody>
</mujoco>
