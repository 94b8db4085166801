<!-- A differential-drive mobile base: a 0.35 m radius, 0.35 m high body with a mast and a sensor head.

     The base moves in the plane on three joints (slide x, slide y, hinge yaw) so that MuJoCo's contact solver
     stops it at walls and people. Three velocity actuators act in the body frame through the "base" site:
     "forward" drives along the heading, "lateral" holds the sideways velocity at zero (the wheels' grip: no
     lateral slip), "turn" drives the yaw rate. Forces are limited, so the base cannot push through contacts.
     Collision bits: contype 2 (robot), conaffinity 1 | 4 (static world and people). Geom group 2. -->
<mujoco model="diffdrive">
  <compiler angle="radian"/>
  <default>
    <default class="robot">
      <geom group="2" contype="2" conaffinity="5" condim="3" friction="0.6 0.005 0.0001"/>
      <joint damping="0" armature="0.1" limited="false"/>
    </default>
  </default>
  <asset>
    <material name="shell" rgba="0.25 0.42 0.62 1" specular="0.1" shininess="0.2"/>
    <material name="bumper" rgba="0.15 0.15 0.17 1"/>
    <material name="accent" rgba="0.1 0.45 0.85 1"/>
  </asset>
  <worldbody>
    <body name="base" childclass="robot">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <site name="base" pos="0 0 0" size="0.02" group="5"/>
      <geom name="chassis" type="cylinder" size="0.35 0.15" pos="0 0 0.2" mass="30" material="shell"/>
      <geom name="bumper" type="cylinder" size="0.352 0.03" pos="0 0 0.08" mass="1" material="bumper"
            contype="0" conaffinity="0"/>
      <geom name="mast" type="cylinder" size="0.03 0.3" pos="-0.05 0 0.65" mass="1" material="bumper"/>
      <geom name="head" type="box" size="0.06 0.1 0.04" pos="0.02 0 0.98" mass="0.5" material="accent"/>
      <geom name="heading" type="box" size="0.06 0.02 0.005" pos="0.27 0 0.352" mass="0.01" material="accent"
            contype="0" conaffinity="0"/>
      <site name="sensor" pos="0.1 0 1.0" size="0.02" group="5"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="forward" site="base" gear="1 0 0 0 0 0" kv="2000" forcelimited="true" forcerange="-300 300"/>
    <velocity name="lateral" site="base" gear="0 1 0 0 0 0" kv="2000" forcelimited="true" forcerange="-600 600"/>
    <velocity name="turn" joint="yaw" kv="300" forcelimited="true" forcerange="-80 80"/>
  </actuator>
</mujoco>
