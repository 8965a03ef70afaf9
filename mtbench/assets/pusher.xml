<!-- The Pusher family's arm and table (mtbench/tasks/pusher.py adds the blocks with MjSpec).
     A planar 3-DoF hand after MAESN's pusher: slide x, slide y and a hinge about z carrying a flat
     paddle, moved by motors against joint damping (top speed about 1 m/s). Blocks slide on the
     table through their own x/y slide joints with damping and dry friction (no table contact). -->
<mujoco model="pusher">
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 -9.81"/>
  <visual><global offwidth="480" offheight="480"/></visual>
  <default>
    <geom contype="1" conaffinity="1" friction="0.5 0.005 0.0001" solref="0.01 1"/>
  </default>
  <worldbody>
    <light pos="0.5 0 3" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <camera name="top" pos="0.45 0 2.2" xyaxes="1 0 0 0 1 0"/>
    <geom name="table" type="plane" size="1.6 1.2 0.1" pos="0.45 0 0" rgba="0.85 0.85 0.8 1" contype="0" conaffinity="0"/>
    <body name="hand" pos="0 0 0.05">
      <joint name="hand_x" type="slide" axis="1 0 0" range="-0.4 1.4" limited="true" damping="10"/>
      <joint name="hand_y" type="slide" axis="0 1 0" range="-1.0 1.0" limited="true" damping="10"/>
      <joint name="hand_rot" type="hinge" axis="0 0 1" damping="0.2" armature="0.01"/>
      <geom name="paddle" type="box" size="0.015 0.07 0.03" mass="1" rgba="0.2 0.2 0.2 1"/>
      <geom name="wrist" type="cylinder" size="0.02 0.035" pos="-0.03 0 0" mass="0.1" rgba="0.4 0.4 0.4 1" contype="0" conaffinity="0"/>
    </body>
    <body name="goal_marker" mocap="true" pos="0 0 -1">
      <geom type="cylinder" size="0.05 0.001" rgba="0.1 0.8 0.1 0.6" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="hand_x" joint="hand_x" gear="10" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="hand_y" joint="hand_y" gear="10" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="hand_rot" joint="hand_rot" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
