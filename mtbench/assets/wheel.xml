<!-- mtbench Wheel robot: a two-wheeled differential-drive cart (mtbench/tasks/wheel.py is its spec).

The chassis slides in x, y and z and turns about z; it cannot roll or pitch, so it never tips and
needs no caster. Gravity presses the two wheels onto the floor, and only wheel-floor friction moves
it: the drive is a real differential drive, not a kinematic shortcut. Each wheel has a torque motor
(ctrl in [-1, 1], gear 0.1 N m) and viscous damping 0.005 N m s, so a wheel's free-running speed is
gear / damping = 20 rad/s, which at radius 0.05 m is a top speed of about 1 m/s.
-->
<mujoco model="mtbench-wheel">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="implicitfast"/>

  <visual>
    <quality shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.8 0.6 0.4 1"/>
    <default class="wheel">
      <geom type="cylinder" size="0.05 0.012" zaxis="0 1 0" contype="1" conaffinity="0"
            friction="1.0 0.005 0.0001" mass="0.1" rgba="0.15 0.15 0.15 1"/>
      <joint type="hinge" axis="0 1 0" damping="0.005" armature="0.0001"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.25 0.28" rgb2="0.28 0.31 0.34"
             width="256" height="256" mark="edge" markrgb="0.35 0.38 0.4"/>
    <material name="grid" texture="grid" texrepeat="16 16" reflectance="0"/>
  </asset>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="8 8 0.1" material="grid" contype="0" conaffinity="1"/>
    <camera name="top" pos="0 0 9" xyaxes="1 0 0 0 1 0"/>
    <body name="chassis" pos="0 0 0.05">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="chassis" type="box" size="0.1 0.08 0.025" pos="0 0 0.03" mass="1.0"/>
      <geom name="nose" type="box" size="0.02 0.03 0.012" pos="0.1 0 0.03" rgba="0.9 0.2 0.2 1" mass="0.01"/>
      <camera name="track" mode="trackcom" pos="0 -3 3" xyaxes="1 0 0 0 0.7 0.7"/>
      <body name="wheel_left" pos="0 0.1 0">
        <joint name="wheel_left" class="wheel"/>
        <geom name="wheel_left" class="wheel"/>
      </body>
      <body name="wheel_right" pos="0 -0.1 0">
        <joint name="wheel_right" class="wheel"/>
        <geom name="wheel_right" class="wheel"/>
      </body>
    </body>
    <!-- Task markers: moved by the env, never collide. -->
    <body name="goal_marker" mocap="true" pos="0 0 -1">
      <geom type="cylinder" size="0.2 0.002" rgba="0.2 0.8 0.3 0.6"/>
    </body>
    <body name="dir_marker" mocap="true" pos="0 0 -1">
      <geom type="capsule" fromto="0 0 0.003 0.6 0 0.003" size="0.02" rgba="0.2 0.5 0.9 0.8"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="left" joint="wheel_left" gear="0.1" ctrlrange="-1 1"/>
    <motor name="right" joint="wheel_right" gear="0.1" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
