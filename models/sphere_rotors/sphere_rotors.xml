<mujoco model="sphere_rotors">
  <!-- Spherical rolling robot driven by two internal rotor pairs (Morinaga, Svinin, Yamamoto,
       IEEE T-RO 2014). Masses, inertias, gains and solver settings are derived in README.md. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- README steps 9-12: RK4 (first-order integrators drift the shell by cm), 0.5 ms (1 ms drifts a
       100 m roll by 3 mm), elliptic cone, impratio 100 and 10 noslip iterations, chosen by
       measuring slip, penetration and spin drift. -->
  <option timestep="0.0005" integrator="RK4" cone="elliptic" impratio="100"
          noslip_iterations="10"/>

  <default>
    <default class="sphere_rotors">
      <joint damping="0" armature="0" frictionloss="0"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <!-- priority 1: the shell's condim, friction, solref and solimp govern the floor contact. -->
        <geom group="3" condim="3" priority="1" friction="1 0 0" solref="0.002 1"
              solimp="0.99 0.999 0.0001 0.5 2" rgba="0.5 0.5 0.5 0.2"/>
      </default>
      <default class="rotor">
        <joint type="hinge" limited="false"/>
        <!-- README step 8: ctrl is the pair speed relative to the shell [rad/s]. -->
        <general ctrlrange="-200 200" forcerange="-44.427 44.427" actrange="-100000 100000"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="shell" pos="0 0 1" childclass="sphere_rotors">
      <freejoint name="root"/>
      <!-- README steps 1-3, 6: thin shell 1.5 kg (2/3 m R^2 = 1), hub 0.5 kg (2/5 m r^2, r = 0.1),
           ballast 2 x 0.5 kg at z = +-0.531758 m (2 m b^2 = 0.2827667 cancels the rotors'
           anisotropy). Sum: 3 kg, diag(1.2847667, 1.2847667, 1.002). -->
      <inertial pos="0 0 0" mass="3" diaginertia="1.28476666666667 1.28476666666667 1.002"/>
      <geom name="shell_collision" class="collision" type="sphere" size="1"/>
      <geom name="shell_visual" class="visual" type="sphere" size="1" rgba="0.6 0.75 0.9 0.25"/>
      <geom name="hub" class="visual" type="sphere" size="0.1" rgba="0.3 0.3 0.3 1"/>
      <geom name="axle_x" class="visual" type="cylinder" size="0.012 0.45" zaxis="1 0 0"
            rgba="0.3 0.3 0.3 1"/>
      <geom name="axle_y" class="visual" type="cylinder" size="0.012 0.45" zaxis="0 1 0"
            rgba="0.3 0.3 0.3 1"/>
      <geom name="ballast_a" class="visual" type="sphere" size="0.05" pos="0 0 0.531758"
            rgba="0.2 0.2 0.2 1"/>
      <geom name="ballast_b" class="visual" type="sphere" size="0.05" pos="0 0 -0.531758"
            rgba="0.2 0.2 0.2 1"/>
      <geom name="ballast_rod" class="visual" type="cylinder" size="0.012 0.531758"
            rgba="0.3 0.3 0.3 1"/>
      <geom name="marker_north" class="visual" type="sphere" size="0.04" pos="0 0 0.98"
            rgba="0.9 0.2 0.2 1"/>
      <geom name="marker_east" class="visual" type="sphere" size="0.04" pos="0.98 0 0"
            rgba="0.2 0.8 0.2 1"/>
      <geom name="marker_south" class="visual" type="sphere" size="0.04" pos="0 0 -0.98"
            rgba="0.2 0.2 0.9 1"/>
      <site name="shell_center" pos="0 0 0"/>

      <!-- README steps 4-5: rim flywheels, m = 1 kg, r = 0.35 m, width 0.04 m, at d = 0.45 m.
           Axial m r^2 = 0.1225; transverse m r^2/2 + m w^2/12 = 0.0613833333333. -->
      <body name="rotor_x_a" pos="0.45 0 0">
        <inertial pos="0 0 0" mass="1" diaginertia="0.1225 0.0613833333333333 0.0613833333333333"/>
        <joint name="rotor_x_a" class="rotor" axis="1 0 0"/>
        <geom name="rotor_x_a_rim" class="visual" type="cylinder" size="0.35 0.02" zaxis="1 0 0"
              rgba="0.85 0.45 0.1 0.9"/>
        <geom name="rotor_x_a_mark" class="visual" type="box" size="0.025 0.03 0.03"
              pos="0 0 0.3" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rotor_x_b" pos="-0.45 0 0">
        <inertial pos="0 0 0" mass="1" diaginertia="0.1225 0.0613833333333333 0.0613833333333333"/>
        <joint name="rotor_x_b" class="rotor" axis="1 0 0"/>
        <geom name="rotor_x_b_rim" class="visual" type="cylinder" size="0.35 0.02" zaxis="1 0 0"
              rgba="0.85 0.45 0.1 0.9"/>
        <geom name="rotor_x_b_mark" class="visual" type="box" size="0.025 0.03 0.03"
              pos="0 0 0.3" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rotor_y_a" pos="0 0.45 0">
        <inertial pos="0 0 0" mass="1" diaginertia="0.0613833333333333 0.1225 0.0613833333333333"/>
        <joint name="rotor_y_a" class="rotor" axis="0 1 0"/>
        <geom name="rotor_y_a_rim" class="visual" type="cylinder" size="0.35 0.02" zaxis="0 1 0"
              rgba="0.1 0.5 0.85 0.9"/>
        <geom name="rotor_y_a_mark" class="visual" type="box" size="0.03 0.025 0.03"
              pos="0 0 0.3" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rotor_y_b" pos="0 -0.45 0">
        <inertial pos="0 0 0" mass="1" diaginertia="0.0613833333333333 0.1225 0.0613833333333333"/>
        <joint name="rotor_y_b" class="rotor" axis="0 1 0"/>
        <geom name="rotor_y_b_rim" class="visual" type="cylinder" size="0.35 0.02" zaxis="0 1 0"
              rgba="0.1 0.5 0.85 0.9"/>
        <geom name="rotor_y_b_mark" class="visual" type="box" size="0.03 0.025 0.03"
              pos="0 0 0.3" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Length = mean angle of the pair, so its velocity is the pair speed (README step 7). -->
    <fixed name="rotor_x">
      <joint joint="rotor_x_a" coef="0.5"/>
      <joint joint="rotor_x_b" coef="0.5"/>
    </fixed>
    <fixed name="rotor_y">
      <joint joint="rotor_y_a" coef="0.5"/>
      <joint joint="rotor_y_b" coef="0.5"/>
    </fixed>
  </tendon>

  <actuator>
    <!-- README step 8: kp = Jr wn^2, kv = 2 zeta wn Jr; Jr = 0.245, wn = 300 rad/s, zeta = 0.7. -->
    <intvelocity name="rotor_x_motor" class="rotor" tendon="rotor_x" kp="22050" kv="102.9"/>
    <intvelocity name="rotor_y_motor" class="rotor" tendon="rotor_y" kp="22050" kv="102.9"/>
  </actuator>

  <sensor>
    <framepos name="shell_pos" objtype="body" objname="shell"/>
    <framequat name="shell_quat" objtype="body" objname="shell"/>
    <framelinvel name="shell_linvel" objtype="body" objname="shell"/>
    <frameangvel name="shell_angvel" objtype="body" objname="shell"/>
    <jointpos name="rotor_x_pos" joint="rotor_x_a"/>
    <jointpos name="rotor_y_pos" joint="rotor_y_a"/>
    <jointvel name="rotor_x_vel" joint="rotor_x_a"/>
    <jointvel name="rotor_y_vel" joint="rotor_y_a"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 1 1 0 0 0 0 0 0 0" act="0 0"/>
  </keyframe>
</mujoco>
