<!-- One lidar ray: a site whose z-axis is the ray direction (length = max range, drawn only).
     The builder attaches one per ray onto each agent's body, on a frame rotated to the ray angle.
     Rays are cast against the other agents' geoms (as VMAS's lidar): icwm_mj.envs.sensors. -->
<mujoco model="lidar">
  <worldbody>
    <site name="ray" type="cylinder" size="0.003 0.175" pos="0 0 0.175" rgba="0.9 0.3 0.2 0.25" group="4"/>
  </worldbody>
</mujoco>
