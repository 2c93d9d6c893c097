<!--
  panda_table.xml with a frictionless tip: the same arm, tool, table, sensors and keyframe, and
  condim="1" on the tip sphere and the table, so their contact has a normal force only (a
  lubricated surface). For compliant motion along the table (task arm7_compliant_surface):
  with the friction of panda_table.xml (1, pyramidal cone) the sliding tip hops on the table at
  the 2 ms step, whatever the z stiffness (the contact force alternates between 0 and ~100 N);
  without friction it slides in contact.

  Tool: a massless body "tool" at the flange carrying a 2 cm sphere whose centre (site "tip") is
  5 cm beyond the flange; touch sensor "tip_touch" (N, >= 0); wrist force / torque sensors at
  the flange. Table: a plane at z = 0.519 m, 1.3 mm below the tip in the home pose.
-->
<mujoco model="panda_table_smooth">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler"/>
  <default>
    <joint type="hinge" axis="0 0 1" armature="0.1" limited="false"/>
    <geom type="capsule" size="0.05" contype="0" conaffinity="0" rgba="0.9 0.9 0.92 1"/>
    <motor ctrllimited="true"/>
    <default class="big">
      <motor ctrlrange="-87 87"/>
    </default>
    <default class="small">
      <motor ctrlrange="-12 12"/>
    </default>
  </default>
  <worldbody>
    <geom name="table" type="plane" pos="0.45 0 0.519" size="0.4 0.5 0.01" contype="0" condim="1"
          conaffinity="1" rgba="0.55 0.45 0.35 1"/>
    <geom name="link0" fromto="0 0 0 0 0 0.283" size="0.06" rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0.333">
      <joint name="joint1" damping="0.692" range="-2.8973 2.8973"/>
      <inertial pos="3.875e-03 2.081e-03 0" mass="4.970684"
                fullinertia="7.0337e-01 7.0661e-01 9.1170e-03 -1.3900e-04 6.7720e-03 1.9169e-02"/>
      <geom fromto="0 0 -0.05 0 0 0.0" size="0.06"/>
      <body name="link2" pos="0 0 0" quat="0.70710678 -0.70710678 0 0">
        <joint name="joint2" damping="1.950" range="-1.7628 1.7628"/>
        <inertial pos="-3.141e-03 -2.872e-02 3.495e-03" mass="0.646926"
                  fullinertia="7.9620e-03 2.8110e-02 2.5995e-02 -3.9250e-03 1.0254e-02 7.0400e-04"/>
        <geom fromto="0 0 0 0 -0.266 0" size="0.06"/>
        <body name="link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
          <joint name="joint3" damping="1.538" range="-2.8973 2.8973"/>
          <inertial pos="2.7518e-02 3.9252e-02 -6.6502e-02" mass="3.228604"
                    fullinertia="3.7242e-02 3.6155e-02 1.0830e-02 -4.7610e-03 -1.1396e-02 -1.2805e-02"/>
          <geom fromto="0 0 -0.08 0.0825 0 0" size="0.055"/>
          <body name="link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
            <joint name="joint4" damping="1.770" range="-3.0718 -0.0698"/>
            <inertial pos="-5.317e-02 1.04419e-01 2.7454e-02" mass="3.587895"
                      fullinertia="2.5853e-02 1.9552e-02 2.8323e-02 7.7960e-03 -1.3320e-03 8.6410e-03"/>
            <geom fromto="0 0 0 -0.0825 0.0 0" size="0.055"/>
            <geom fromto="-0.0825 0 0 -0.0825 0.30 0" size="0.055"/>
            <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
              <joint name="joint5" damping="1.730" range="-2.8973 2.8973"/>
              <inertial pos="-1.1953e-02 4.1065e-02 -3.8437e-02" mass="1.225946"
                        fullinertia="3.5549e-02 2.9474e-02 8.6270e-03 -2.1170e-03 -4.0370e-03 2.2900e-04"/>
              <geom fromto="0 0 -0.2 0 0 -0.02" size="0.045"/>
              <body name="link6" pos="0 0 0" quat="0.70710678 0.70710678 0 0">
                <joint name="joint6" damping="1.257" range="-0.0175 3.7525"/>
                <inertial pos="6.0149e-02 -1.4117e-02 -1.0517e-02" mass="1.666555"
                          fullinertia="1.9640e-03 4.3540e-03 5.4330e-03 1.0900e-04 -1.1580e-03 3.4100e-04"/>
                <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                <body name="link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                  <joint name="joint7" damping="1.459" range="-2.8973 2.8973"/>
                  <inertial pos="1.0517e-02 -4.252e-03 6.1597e-02" mass="7.35522e-01"
                            fullinertia="1.2516e-02 1.0027e-02 4.8150e-03 -4.2800e-04 -1.1960e-03 -7.4100e-04"/>
                  <geom fromto="0 0 0 0 0 0.107" size="0.04"/>
                  <site name="ee" pos="0 0 0.107"/>
                  <body name="tool" pos="0 0 0.107">
                    <site name="wrist" pos="0 0 0" size="0.01"/>
                    <geom name="shaft" fromto="0 0 0 0 0 0.05" size="0.012"/>
                    <geom name="tip" type="sphere" pos="0 0 0.05" size="0.02" contype="1" condim="1"
                          conaffinity="0" rgba="0.8 0.3 0.3 1"/>
                    <site name="tip" pos="0 0 0.05" size="0.03"/>
                    <body name="payload" pos="0 0 0">
                      <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="joint1" class="big"/>
    <motor name="tau2" joint="joint2" class="big"/>
    <motor name="tau3" joint="joint3" class="big"/>
    <motor name="tau4" joint="joint4" class="big"/>
    <motor name="tau5" joint="joint5" class="small"/>
    <motor name="tau6" joint="joint6" class="small"/>
    <motor name="tau7" joint="joint7" class="small"/>
  </actuator>
  <sensor>
    <force name="wrist_force" site="wrist"/>
    <torque name="wrist_torque" site="wrist"/>
    <touch name="tip_touch" site="tip"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0 -0.785398 0 -2.356194 0 1.570796 0.785398"/>
  </keyframe>
</mujoco>
