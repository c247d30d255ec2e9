<!--
  Snowflake parafoil + payload, 9 degrees of freedom (paper section II.A, Fig. 1b).

  Bodies and frames (MuJoCo convention: world x, y horizontal, z up; body axes x forward,
  y left, z up):
    canopy  - free joint "root" whose origin is the confluence point C, so qpos[0:3] is the
              position of C [m] and qpos[3:7] the canopy attitude.  The canopy's centre of mass,
              aerodynamic centre and apparent-mass point ("canopy_ac") are 1.1 m above C.
    payload - ball joint "confluence" at C (payload attitude relative to the canopy); its
              centre of mass ("payload_cm") hangs 0.15 m below C.
  Masses and inertias here are the Snowflake 9-DOF split of alhat_mj/physics/params.py; alhat_mj
  rewrites them from a ParafoilParams object when it builds the model, so this file is also a
  valid stand-alone model of the default preset.  No geom collides: touchdown is detected
  geometrically by the landing task (payload bottom at z = 0), not by contact.  So the model
  has no contacts and no constraints at all (no equality, joint limit or friction loss), and
  the collision and constraint stages are switched off (<flag contact="disable"
  constraint="disable"/>): they found nothing and cost about 3 us of a 26 us RK4 step
  (docs/platform.md).  Enable them again if you add a contact pair or a constraint.
  Aerodynamics, apparent mass and the relative-yaw spring-damper are applied through
  mjcb_passive (compiled C, or the Python specification); MuJoCo's own fluid model is off
  (density = viscosity = 0).

  Brakes: two actuators with first-order dynamics (dyntype filter, time constant dynprm [s]);
  ctrl is the commanded deflection in [0, 1], act the actual deflection.  They transmit no
  force (gain 0): the deflection enters the aerodynamics.  "filter" is integrated exactly
  enough by RK4 (the default); alhat_mj switches to "filterexact" for Euler-type integrators,
  where it is exact (under RK4 filterexact lags by half a step).
-->
<mujoco model="parafoil">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="RK4" gravity="0 0 -9.81" density="0" viscosity="0">
    <flag contact="disable" constraint="disable"/>
  </option>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
    <default class="brake">
      <general dyntype="filter" dynprm="0.3" gaintype="fixed" gainprm="0" biastype="none"
               ctrlrange="0 1" gear="0 0 0 0 0 0"/>
    </default>
  </default>

  <asset>
    <material name="canopy" rgba="0.95 0.45 0.1 1"/>
    <material name="line" rgba="0.2 0.2 0.2 1"/>
    <material name="payload" rgba="0.25 0.35 0.6 1"/>
  </asset>

  <worldbody>
    <body name="canopy" pos="0 0 500">
      <freejoint name="root"/>
      <inertial pos="0 0 1.1" mass="0.27" diaginertia="0.041 0.0127 0.0536"/>
      <site name="confluence" size="0.02"/>
      <site name="canopy_ac" pos="0 0 1.1" size="0.02"/>
      <!-- drawn canopy: chord x span x thickness, pitched by the rigging angle (-12 deg) -->
      <geom name="canopy" class="visual" type="ellipsoid" size="0.375 0.675 0.0375"
            pos="0 0 1.1" euler="0 0.2094 0" material="canopy"/>
      <geom name="line_fl" class="visual" type="capsule" size="0.004" fromto="0 0 0 0.3 0.6 1.08" material="line"/>
      <geom name="line_fr" class="visual" type="capsule" size="0.004" fromto="0 0 0 0.3 -0.6 1.08" material="line"/>
      <geom name="line_rl" class="visual" type="capsule" size="0.004" fromto="0 0 0 -0.3 0.6 1.16" material="line"/>
      <geom name="line_rr" class="visual" type="capsule" size="0.004" fromto="0 0 0 -0.3 -0.6 1.16" material="line"/>
      <body name="payload">
        <joint name="confluence" type="ball"/>
        <inertial pos="0 0 -0.15" mass="2.13" diaginertia="0.008 0.008 0.008"/>
        <site name="payload_cm" pos="0 0 -0.15" size="0.02"/>
        <geom name="payload" type="box" size="0.075 0.075 0.075" pos="0 0 -0.15" mass="0"
              material="payload" contype="0" conaffinity="0" group="2"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="brake_left" class="brake" site="confluence"/>
    <general name="brake_right" class="brake" site="confluence"/>
  </actuator>

  <keyframe>
    <key name="trim" qpos="0 0 500 0.999946107 0 0.0103818432 0 0.999976248 0 0.00689225789 0" qvel="7.14146906 0 -3.83259704 0 0 0 0 0 0" act="0 0"/>
  </keyframe>
</mujoco>
