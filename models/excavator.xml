<!--
  Front attachment of a 20-t class hydraulic excavator: boom, arm and bucket.
  Frame: x forward, z up, origin at the boom foot pin; hinge axes are -y, so joint angles are
  counter-clockwise in the x-z plane. Each link body's x axis runs along its link line
  (joint to next joint; bucket: pivot to tip).
  Inertial numbers: paper Table 1 (mass, inertia about the centre of mass, L, l, delta).
  Cylinder pins: tools/pin_geometry.py; every chosen number is explained in models/README.md.
  Hydraulic cylinders are simulated in Python (excavator_mj.hydraulics); here each cylinder is a
  spatial tendon between its pins (length = h(theta), moment arm = dh/dtheta) carrying the
  cylinder's pressure force through a gear-1 force actuator. The tendon damping is the
  cylinder's viscous friction D (paper eq. 4) and the tendon range is the cylinder stroke
  [z, z + S_t], so the stroke end stops are MuJoCo limit constraints.
-->
<mujoco model="excavator">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <default class="excavator">
      <joint type="hinge" axis="0 -1 0" limited="false"/>
      <geom type="capsule" contype="0" conaffinity="0" group="2" density="0"/>
      <site size="0.06" group="3" rgba="0.9 0.2 0.2 1"/>
      <default class="cylinder">
        <tendon width="0.07" rgba="0.75 0.75 0.78 1" damping="5000" limited="true"
                solreflimit="0.005 1" solimplimit="0.95 0.99 0.001"/>
      </default>
      <default class="steel">
        <geom rgba="0.95 0.72 0.1 1"/>
      </default>
      <default class="dark">
        <geom rgba="0.2 0.2 0.22 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="excavator">
      <!-- upper structure (turret) and undercarriage: visual only, fixed to the world -->
      <geom name="turret" class="dark" type="box" pos="-1.6 0 -0.6" size="1.5 1.2 0.7"/>
      <geom name="cab" class="steel" type="box" pos="-0.4 0.9 0.0" size="0.5 0.45 0.7"/>
      <geom name="tracks" class="dark" type="box" pos="-1.2 0 -1.55" size="2.2 1.3 0.4"/>
      <geom name="boom_foot_bracket" class="dark" fromto="-0.3 0 0 0.318281 0 -0.874469" size="0.18"/>
      <site name="boom_cyl_a" pos="0.318281 0 -0.874469"/>

      <body name="boom">
        <inertial pos="3.035268 0 0.579008" mass="1260" diaginertia="3100 31000 31000"/>
        <joint name="boom" range="-0.523599 1.047198"/>
        <geom name="boom_heel" class="steel" fromto="0 0 0 2.6 0 0.75" size="0.22"/>
        <geom name="boom_nose" class="steel" fromto="2.6 0 0.75 5.64 0 0" size="0.2"/>
        <geom name="boom_cyl_bracket" class="steel" fromto="2.45 0 0.5 2.587509 0 -0.456248" size="0.1"/>
        <site name="boom_cyl_b" pos="2.587509 0 -0.456248"/>
        <site name="arm_cyl_a" pos="3.047154 0 0.694751"/>

        <body name="arm" pos="5.64 0 0">
          <inertial pos="0.862039 0 0.221334" mass="638" diaginertia="260 2600 2600"/>
          <joint name="arm" range="-2.617994 -0.698132"/>
          <geom name="arm_link" class="steel" fromto="-0.879270 0 0.076926 3.03 0 0" size="0.16"/>
          <site name="arm_cyl_b" pos="-0.879270 0 0.076926"/>
          <site name="bucket_cyl_a" pos="0.878572 0 0.379355"/>

          <body name="bucket" pos="3.03 0 0">
            <inertial pos="0.623538 0 0.36" mass="562" diaginertia="68 680 680"/>
            <joint name="bucket" range="-1.396263 0.523599"/>
            <geom name="bucket_back" class="dark" fromto="-0.237903 0 0.653632 1.29 0 0" size="0.1"/>
            <geom name="bucket_shell" class="dark" type="box" pos="0.7 0 0.35" size="0.55 0.55 0.06" euler="0 0.3 0"/>
            <geom name="bucket_lip" class="dark" fromto="0 0 0 1.29 0 0" size="0.07"/>
            <site name="bucket_cyl_b" pos="-0.237903 0 0.653632"/>
            <site name="payload" pos="0.65 0 0.25"/>
            <site name="tip" pos="1.29 0 0" rgba="0.1 0.8 0.1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="boom_cyl" class="cylinder" range="1.88 3.196">
      <site site="boom_cyl_a"/>
      <site site="boom_cyl_b"/>
    </spatial>
    <spatial name="arm_cyl" class="cylinder" range="1.97 3.408">
      <site site="arm_cyl_a"/>
      <site site="arm_cyl_b"/>
    </spatial>
    <spatial name="bucket_cyl" class="cylinder" range="1.62 2.754">
      <site site="bucket_cyl_a"/>
      <site site="bucket_cyl_b"/>
    </spatial>
  </tendon>

  <actuator>
    <!-- the cylinder force F = A1 p1 - A2 p2 [N], computed in Python each step; positive extends -->
    <motor name="boom_cyl" tendon="boom_cyl" gear="1"/>
    <motor name="arm_cyl" tendon="arm_cyl" gear="1"/>
    <motor name="bucket_cyl" tendon="bucket_cyl" gear="1"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.523599 -1.658063 -0.698132"/>
  </keyframe>
</mujoco>
