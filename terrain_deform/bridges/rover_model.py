"""The project's own MJCF: a four-wheel rover (chassis, sprung wheels, velocity-driven hinges) and
a one-wheel rig, each on an hfield that carries a TerrainSimulator's heights."""
from __future__ import annotations

from ..core.model import GRAVITY
from .mujoco import TerrainWithHeights, hfield_xml

WHEELS = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
WHEEL_RADIUS = 0.15  # m
WHEEL_WIDTH = 0.1  # m
WHEEL_MASS = 5.0  # kg
CHASSIS_MASS = 30.0  # kg: 50 kg with the wheels
HALF_WHEELBASE = 0.3  # m
HALF_TRACK = 0.3  # m
SUSPENSION_STIFFNESS = 3000.0  # N/m: 2.5 cm of sag under the chassis' quarter
SUSPENSION_DAMPING = 150.0  # N s/m: half of critical for a quarter chassis
DRIVE_GAIN = 30.0  # N m per rad/s of spin error
TIMESTEP = 0.002  # s
ROVER_MASS = CHASSIS_MASS + 4 * WHEEL_MASS  # kg
STATIC_WHEEL_LOAD = ROVER_MASS * GRAVITY / 4  # N, each wheel's on level ground


def rover_mjcf(terrain: TerrainWithHeights, start=(1.0, None), heading_deg: float = 0.0) -> str:
    """The rover standing at start (x, y; y None: the grid's middle) with its wheels on the
    ground; actuators drive_<wheel> take the wheel's spin, rad/s."""
    g = terrain.geometry
    x = start[0]
    y = start[1] if start[1] is not None else g.origin_y + 0.5 * g.extent_y
    ground = float(terrain.heights_at([x], [y])[0][0])
    z = ground + WHEEL_RADIUS + 0.1  # the chassis' centre, its wheels' hubs 0.1 m below it
    asset, geom = hfield_xml(terrain)
    wheels = []
    for name in WHEELS:
        fx = HALF_WHEELBASE if name[-2] == "f" else -HALF_WHEELBASE
        fy = HALF_TRACK if name[-1] == "l" else -HALF_TRACK
        wheels.append(f"""
      <body name="{name}" pos="{fx} {fy} -0.1">
        <joint name="suspension_{name[-2:]}" type="slide" axis="0 0 1" stiffness="{SUSPENSION_STIFFNESS}"
               damping="{SUSPENSION_DAMPING}" range="-0.1 0.1" limited="true"/>
        <joint name="spin_{name[-2:]}" type="hinge" axis="0 1 0" damping="0.05"/>
        <geom name="{name}" type="cylinder" size="{WHEEL_RADIUS} {WHEEL_WIDTH / 2}" euler="-90 0 0"
              mass="{WHEEL_MASS}"/>
      </body>""")
    actuators = "\n".join(f'    <velocity name="drive_{n[-2:]}" joint="spin_{n[-2:]}" kv="{DRIVE_GAIN}" '
                          f'ctrlrange="-30 30" forcerange="-60 60"/>' for n in WHEELS)
    return f"""<mujoco model="terrain_deform_rover">
  <option timestep="{TIMESTEP}" integrator="implicitfast"/>
  <asset>{asset}</asset>
  <worldbody>
    {geom}
    <body name="chassis" pos="{x} {y} {z}" euler="0 0 {heading_deg}">
      <freejoint/>
      <geom name="chassis" type="box" size="0.4 0.22 0.06" mass="{CHASSIS_MASS}"/>{''.join(wheels)}
    </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>
</mujoco>"""


def wheel_rig_mjcf(terrain: TerrainWithHeights, mass: float, radius: float = 0.3, width: float = 0.2,
                   position=(0.8, 0.8), drive: bool = False) -> str:
    """One cylinder wheel with its height free (a slide joint); drive=True adds a slide along x
    and the axle's hinge, each with a velocity actuator (drive_x, m/s; drive_spin, rad/s), as a
    single-wheel test rig holds them."""
    x, y = position
    ground = float(terrain.heights_at([x], [y])[0][0])
    asset, geom = hfield_xml(terrain)
    joints = '<joint name="height" type="slide" axis="0 0 1"/>'
    actuators = ""
    if drive:
        joints += ('\n      <joint name="travel" type="slide" axis="1 0 0"/>'
                   '\n      <joint name="spin" type="hinge" axis="0 1 0"/>')
        actuators = ('<actuator><velocity name="drive_x" joint="travel" kv="20000"/>'
                     '<velocity name="drive_spin" joint="spin" kv="2000"/></actuator>')
    return f"""<mujoco model="terrain_deform_wheel_rig">
  <option timestep="{TIMESTEP}" integrator="implicitfast"/>
  <asset>{asset}</asset>
  <worldbody>
    {geom}
    <body name="wheel" pos="{x} {y} {ground + radius}">
      {joints}
      <geom name="wheel" type="cylinder" size="{radius} {width / 2}" euler="-90 0 0" mass="{mass}"/>
    </body>
  </worldbody>
  {actuators}
</mujoco>"""
