<!-- The parafoil over a flat ground.  Render-cost settings follow docs/platform.md: no MSAA,
     coarse plane grid (third size value = grid spacing, 5 m). -->
<mujoco model="parafoil scene">
  <include file="parafoil.xml"/>
  <visual>
    <quality offsamples="0" numslices="12" numstacks="6"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
    <map znear="0.01" zfar="5000"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.95 1"
             width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.6 0.35" rgb2="0.4 0.55 0.3"
             width="512" height="512"/>
    <material name="ground" texture="grid" texrepeat="50 50"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 100" dir="0 0 -1" castshadow="false"/>
    <geom name="ground" type="plane" size="2000 2000 100" material="ground"/>
  </worldbody>
</mujoco>
