<!-- Base of every scene: planar world (no gravity), floor that collides with nothing, light.
     The builder sets option/@timestep and @integrator per env. -->
<mujoco model="arena">
  <compiler angle="radian"/>
  <option timestep="0.05" integrator="Euler" gravity="0 0 0"/>
  <visual>
    <global offwidth="960" offheight="960"/>
  </visual>
  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="8 8 0.1" contype="0" conaffinity="0" rgba="0.93 0.93 0.93 1"/>
  </worldbody>
</mujoco>
