"""Basilisk high-fidelity backend of the LEO task (paper Sec. IV.B, Fig. 8).

One :class:`BasiliskLEOSim` is one spacecraft simulated with Basilisk's own flight-software
and hardware modules, built once and re-initialised cheaply at every :meth:`reset`. Import this
module only when Basilisk (``bsk``) is wanted: it imports Basilisk at module level.

Simulation (Fig. 8), all Basilisk modules:

* **Dynamics task** (``dynamics_dt_s``, RK4): ``spacecraft`` hub (330 kg box), Earth
  point-mass gravity, optionally with J2 (``simIncludeGravBody.createEarth``, explicit
  coefficients: no data file), optionally the Earth's gravity-gradient torque
  (``GravityGradientEffector``, ``gravity_gradient``), three Honeywell HR16
  wheels on the body axes (``simIncludeRW``, 50 N m s, 0.2 N m, 6000 rpm hardware limit) in a
  ``reactionWheelStateEffector``, eight MOOG Monarc-1 thrusters (``simIncludeThruster``) in a
  ``thrusterDynamicEffector``, a constant body-frame disturbance torque (``extForceTorque``).
* **Sensing and power task** (``fsw_dt_s``): ``simpleNav`` (no noise), ``eclipse`` (conical
  shadow of the Earth), ``simpleSolarPanel``, ``simplePowerSink`` (constant load) and
  ``simpleBattery``.
* **Guidance task** (``fsw_dt_s``, always running so that the nadir error is known in every
  mode): ``hillPoint`` + ``attTrackingError`` (science = nadir / Hill-frame pointing) and
  ``locationPointing`` turning the panel normal to the Sun (charge and desaturation).
* **Desaturation task** (``fsw_dt_s``, enabled only in mode 2): ``thrMomentumManagement``
  (hs_min), ``thrForceMapping`` and ``thrMomentumDumping`` commanding the thrusters.
* **Control task** (``fsw_dt_s``): ``mrpFeedback`` (K, P, integral off) + ``rwMotorTorque``.

No SPICE and no downloaded support data: the Sun's position is a standalone
``SpicePlanetStateMsg`` / ``EphemerisMsg`` pair written from the low-precision solar ephemeris
of the Astronomical Almanac (about 0.01 deg) at the start of every decision (the Sun moves
0.002 deg in 180 s); the Earth sits at the inertial origin with its own standalone message.

Mode switching (paper Eq. 17's T): the ``mrpFeedback`` guidance input is re-subscribed to the
nadir tracking error (mode 0) or the sun-pointing error (modes 1 and 2), and the desaturation
task is enabled, with its three modules reset so that a fresh momentum-dump request is
computed, only in mode 2 (as bsk_rl does).

Reset re-initialises the one simulation (``InitializeSimulation`` again: every module's
``Reset`` at t = 0 with the new initial states, time back to 0); about 1 ms, no rebuild and no
memory growth (4,100 decisions over 41 resets). Basilisk's "state registered more than once"
warnings of that re-use are silenced by creating the modules with the default log level at
``BSK_ERROR`` (so their other warnings are silenced too; errors still raise).

Time steps. The paper integrates the dynamics at 0.1 s; the default here is 1 s, about 8x
faster. Over a 60-decision random-mode episode the two differ by at most 0.001 Wh of charge,
17 rpm of wheel speed and 0.005 in nadir MRP error; nadir and sun settling agree to 1e-8.
The largest difference is in dumping: thruster on-times shorter than the dynamics step are
resolved only to the step, so a dump ends at ~4.2 N m s with 1 s against ~4.0 with 0.1 s.

Reward (paper Eq. 18): science mode only, ``1 / (1 + sigma^T sigma) / n_decisions`` with
sigma the MRP error w.r.t. nadir *at the end* of the decision (the state the agent observes
next); failure (stored charge <= 0 at any sample of the interval, or any wheel faster than
``wheel_speed_limit_rpm`` at any sample) gives -1 and names the reason.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Any

import numpy as np
from Basilisk.architecture import bskLogging, messaging
from Basilisk.fswAlgorithms import (
    attTrackingError,
    hillPoint,
    locationPointing,
    mrpFeedback,
    rwMotorTorque,
    thrForceMapping,
    thrMomentumDumping,
    thrMomentumManagement,
)
from Basilisk.simulation import (
    GravityGradientEffector,
    eclipse,
    extForceTorque,
    gravityEffector,
    reactionWheelStateEffector,
    simpleBattery,
    simpleNav,
    simplePowerSink,
    simpleSolarPanel,
    spacecraft,
    thrusterDynamicEffector,
)
from Basilisk.utilities import (
    SimulationBaseClass,
    orbitalMotion,
    simIncludeGravBody,
    simIncludeRW,
    simIncludeThruster,
)

from opsrl.tasks.leo.ephemeris import julian_date, sun_position_m
from opsrl.tasks.leo.params import (
    THRUSTER_DIR_B,
    THRUSTER_POS_B,
    LEOInitialCondition,
    LEOParams,
)

RPM_TO_RAD_S = 2.0 * math.pi / 60.0
FAILURE_BATTERY = "battery_empty"
FAILURE_WHEEL = "wheel_overspeed"


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


class BasiliskLEOSim:
    """One LEO spacecraft in Basilisk, advanced one decision interval per :meth:`step`.

    Args:
        params: task parameters (``dynamics_dt_s``, ``fsw_dt_s``, ``decision_dt_s`` set the
            time steps [s]).
        record_trace: return per-``fsw_dt_s`` time series of the last decision under
            ``"trace"`` in the step summary (for surrogate calibration). Failure detection
            uses the same samples either way.

    Modes: 0 science (nadir), 1 charge (sun pointing), 2 desaturation (sun pointing +
    thruster momentum dumping). A new mode acts from the first flight-software update of its
    decision, so the wheel command of the previous decision's last update (one
    ``fsw_dt_s``) still applies at its start, as on board.

    Summary (``reset`` and ``step``; values at the end of the decision):

    =====================  =====  ==========================================================
    key                    shape  meaning
    =====================  =====  ==========================================================
    time_s                 ()     simulated time since reset [s]
    r_BN_N_m, v_BN_N_m_s   (3,)   inertial position [m] and velocity [m/s]
    sigma_BN               (3,)   body attitude w.r.t. inertial, MRP
    sigma_BR               (3,)   attitude error w.r.t. the active mode's reference, MRP
                                  (nadir after ``reset``)
    sigma_BR_nadir         (3,)   attitude error w.r.t. nadir (Hill frame), MRP
    omega_BN_rad_s         (3,)   body rate w.r.t. inertial, body frame [rad/s]
    wheel_speed_rpm        (3,)   wheel speeds about body x, y, z [rpm]
    stored_charge_wh       ()     battery charge [W h]
    shadow_factor          ()     1 sunlit, 0 umbra (Basilisk ``eclipse``)
    eclipse                ()     1.0 if shadow_factor < 0.5 else 0.0
    power_generated_w      ()     solar-panel output [W]
    sun_direction_N        (3,)   unit vector to the Sun, inertial
    reward                 ()     paper Eq. 18 (science only), -1 on failure, 0 otherwise
    failed                 bool   battery empty or wheel over-speed during the decision
    failure_reason         str    ``""``, ``"battery_empty"`` or ``"wheel_overspeed"``
    mode                   int    the decision's mode (``step`` only)
    decision               int    decisions taken since reset (``step`` only)
    trace                  dict   per-``fsw_dt_s`` arrays of the decision (``step`` only,
                                  ``record_trace``): time_s, stored_charge_wh,
                                  wheel_speed_rpm (n, 3), sigma_BR_norm,
                                  sigma_BR_nadir_norm, omega_BN_norm_rad_s, shadow_factor,
                                  power_generated_w
    =====================  =====  ==========================================================
    """

    n_modes = 3

    def __init__(self, params: LEOParams, record_trace: bool = True) -> None:
        self.params = params
        self.record_trace = record_trace
        self._epoch_jd = julian_date(datetime.fromisoformat(params.epoch_utc))
        self._mode = -1
        self._step_count = 0
        self._initialized = False
        previous = bskLogging.getDefaultLogLevel()
        bskLogging.setDefaultLogLevel(bskLogging.BSK_ERROR)
        try:
            self._build()
        finally:
            bskLogging.setDefaultLogLevel(previous)

    # -- construction --------------------------------------------------------------------
    def _add_dynamics(self, model: Any, priority: int) -> None:
        self.sim.AddModelToTask("dynTask", model, priority)
        if self._fine_desat:
            self.sim.AddModelToTask("dynTaskFine", model, priority)

    def _select_dynamics(self, fine: bool) -> None:
        if self._fine_desat:
            self.sim.enableTask("dynTaskFine" if fine else "dynTask")
            self.sim.disableTask("dynTask" if fine else "dynTaskFine")

    def _build(self) -> None:
        """Create every Basilisk task and module once (Fig. 8); :meth:`reset` re-uses them."""
        p = self.params
        sim = SimulationBaseClass.SimBaseClass()
        sim.SetProgressBar(False)
        self.sim = sim
        dyn_proc = sim.CreateNewProcess("dynamics", 200)
        fsw_proc = sim.CreateNewProcess("fsw", 100)
        dyn_ns, fsw_ns = _ns(p.dynamics_dt_s), _ns(p.fsw_dt_s)
        dyn_proc.addTask(sim.CreateNewTask("dynTask", dyn_ns), 100)
        # Desaturation decisions integrate the same dynamics modules at desat_dynamics_dt_s:
        # the thruster effector samples on-times at the integrator's sub-steps, so at 1 s a
        # pulse delivers 1/6 or 5/6 s of thrust (measured: a 0.56 N m s request became
        # 0.87 N m s, 60 deg off). Exactly one of the two tasks is enabled at a time.
        self._fine_desat = p.desat_dynamics_dt_s < p.dynamics_dt_s
        if self._fine_desat:
            dyn_proc.addTask(sim.CreateNewTask("dynTaskFine", _ns(p.desat_dynamics_dt_s)), 100)
        fsw_proc.addTask(sim.CreateNewTask("sensTask", fsw_ns), 100)
        fsw_proc.addTask(sim.CreateNewTask("guidTask", fsw_ns), 90)
        fsw_proc.addTask(sim.CreateNewTask("desatTask", fsw_ns), 80)
        fsw_proc.addTask(sim.CreateNewTask("ctrlTask", fsw_ns), 70)
        fsw_proc.addTask(sim.CreateNewTask("recTask", fsw_ns), 10)
        earth = self._build_hub_and_gravity()
        self._build_wheels()
        self._build_thrusters()
        self._build_gravity_gradient(earth)
        self._build_disturbance()
        self._build_ephemerides()
        self._build_sensing_and_power()
        self._build_guidance()
        self._build_desaturation()
        self._build_control()
        self._build_recorders()

    def _build_hub_and_gravity(self) -> Any:
        """Spacecraft hub (mass, inertia) and Earth gravity (point mass, + J2 if set).

        Returns:
            The Earth gravity body (the gravity-gradient effector reads its name).
        """
        p = self.params
        sc = spacecraft.Spacecraft()
        sc.ModelTag = "opsrlLEO"
        sc.hub.mHub = p.mass_kg
        sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
        sc.hub.IHubPntBc_B = p.inertia_kg_m2.tolist()
        self.grav_factory = simIncludeGravBody.gravBodyFactory()
        earth = self.grav_factory.createEarth()
        earth.isCentralBody = True
        earth.mu = p.mu_earth_m3_s2
        earth.radEquator = p.earth_radius_km * 1e3
        if p.earth_j2 > 0.0:
            # J2 only, fully normalised: C20bar = -J2 / sqrt(5); no data file is read.
            harmonics = gravityEffector.SphericalHarmonicsGravityModel()
            harmonics.muBody = p.mu_earth_m3_s2
            harmonics.radEquator = p.earth_radius_km * 1e3
            harmonics.maxDeg = 2
            harmonics.cBar = [[1.0], [0.0, 0.0], [-p.earth_j2 / math.sqrt(5.0), 0.0, 0.0]]
            harmonics.sBar = [[0.0], [0.0, 0.0], [0.0, 0.0, 0.0]]
            earth.gravityModel = harmonics
        self.grav_factory.addBodiesTo(sc)
        self._add_dynamics(sc, 100)
        self.sc = sc
        return earth

    def _build_wheels(self) -> None:
        """Three HR16 reaction wheels on the body axes in one state effector."""
        p, sc = self.params, self.sc
        self.rw_factory = simIncludeRW.rwFactory()
        for axis in np.eye(3):
            self.rw_factory.create(
                "Honeywell_HR16", axis.tolist(), maxMomentum=p.wheel_max_momentum_nms, Omega=0.0
            )
        rw = reactionWheelStateEffector.ReactionWheelStateEffector()
        rw.ModelTag = "reactionWheels"
        self.rw_factory.addToSpacecraft(sc.ModelTag, rw, sc)
        self._add_dynamics(rw, 300)
        self.rw = rw
        self.rw_config_msg = self.rw_factory.getConfigMessage()

    def _build_thrusters(self) -> None:
        """Eight MOOG Monarc-1 desaturation thrusters (``THRUSTER_POS_B`` / ``_DIR_B``)."""
        sc = self.sc
        thr = thrusterDynamicEffector.ThrusterDynamicEffector()
        thr.ModelTag = "desatThrusters"
        self.thr_factory = simIncludeThruster.thrusterFactory()
        for pos, direction in zip(THRUSTER_POS_B, THRUSTER_DIR_B, strict=True):
            self.thr_factory.create("MOOG_Monarc_1", list(pos), list(direction))
        self.thr_factory.addToSpacecraft("desatThrusters", thr, sc)
        self._add_dynamics(thr, 299)
        self.thr = thr
        self.thr_config_msg = self.thr_factory.getConfigMessage()

    def _build_gravity_gradient(self, earth: Any) -> None:
        """Earth gravity-gradient torque, only with ``params.gravity_gradient``."""
        p, sc = self.params, self.sc
        # Gravity-gradient torque (optional, params.py): first-order, Earth only. The effector
        # reads the Earth's position and mu from the gravity body's state-engine properties.
        self.gravity_gradient = None
        if p.gravity_gradient:
            gg = GravityGradientEffector.GravityGradientEffector()
            gg.ModelTag = "gravityGradient"
            gg.addPlanetName(earth.planetName)
            sc.addDynamicEffector(gg)
            self._add_dynamics(gg, 297)
            self.gravity_gradient = gg

    def _build_disturbance(self) -> None:
        """Constant body-frame disturbance torque (``disturbance_torque_nm``) [N m]."""
        p, sc = self.params, self.sc
        ext = extForceTorque.ExtForceTorque()
        ext.ModelTag = "disturbance"
        ext.extTorquePntB_B = [[v] for v in p.disturbance_torque_nm]
        sc.addDynamicEffector(ext)
        self._add_dynamics(ext, 298)
        self.ext = ext

    def _build_ephemerides(self) -> None:
        """Standalone Sun and Earth ephemeris messages (no SPICE)."""
        self.sun_spice_msg = messaging.SpicePlanetStateMsg()
        self.sun_ephem_msg = messaging.EphemerisMsg()
        earth_state = messaging.SpicePlanetStateMsgPayload()
        earth_state.PlanetName = "earth"
        earth_state.J20002Pfix = np.eye(3).tolist()
        self.earth_spice_msg = messaging.SpicePlanetStateMsg().write(earth_state)
        self._write_sun(0.0)

    def _build_sensing_and_power(self) -> None:
        """Navigation, eclipse, solar panel, bus load and battery (sensing task)."""
        p, sim, sc = self.params, self.sim, self.sc
        nav = simpleNav.SimpleNav()
        nav.ModelTag = "simpleNav"
        nav.scStateInMsg.subscribeTo(sc.scStateOutMsg)
        sim.AddModelToTask("sensTask", nav, 100)
        self.nav = nav

        ecl = eclipse.Eclipse()
        ecl.ModelTag = "eclipse"
        ecl.sunInMsg.subscribeTo(self.sun_spice_msg)
        ecl.addPlanetToModel(self.earth_spice_msg)
        ecl.addSpacecraftToModel(sc.scStateOutMsg)
        sim.AddModelToTask("sensTask", ecl, 99)
        self.eclipse = ecl

        panel = simpleSolarPanel.SimpleSolarPanel()
        panel.ModelTag = "solarPanel"
        panel.stateInMsg.subscribeTo(sc.scStateOutMsg)
        panel.sunInMsg.subscribeTo(self.sun_spice_msg)
        panel.sunEclipseInMsg.subscribeTo(ecl.eclipseOutMsgs[0])
        panel.setPanelParameters(list(p.panel_normal_b), p.panel_area_m2, p.panel_efficiency)
        sim.AddModelToTask("sensTask", panel, 98)
        self.panel = panel

        sink = simplePowerSink.SimplePowerSink()
        sink.ModelTag = "busLoad"
        sink.nodePowerOut = -p.load_w
        sink.powerStatus = 1
        sim.AddModelToTask("sensTask", sink, 97)
        self.sink = sink

        bat = simpleBattery.SimpleBattery()
        bat.ModelTag = "battery"
        bat.storageCapacity = p.battery_capacity_j
        bat.storedCharge_Init = p.battery_capacity_j
        bat.addPowerNodeToModel(panel.nodePowerOutMsg)
        bat.addPowerNodeToModel(sink.nodePowerOutMsg)
        sim.AddModelToTask("sensTask", bat, 96)
        self.battery = bat

    def _build_guidance(self) -> None:
        """Nadir (Hill-frame) tracking error and sun pointing (guidance task)."""
        p, sim, nav = self.params, self.sim, self.nav
        hill = hillPoint.hillPoint()
        hill.ModelTag = "hillPoint"
        hill.transNavInMsg.subscribeTo(nav.transOutMsg)
        sim.AddModelToTask("guidTask", hill, 100)
        att_err = attTrackingError.attTrackingError()
        att_err.ModelTag = "nadirError"
        att_err.attNavInMsg.subscribeTo(nav.attOutMsg)
        att_err.attRefInMsg.subscribeTo(hill.attRefOutMsg)
        sim.AddModelToTask("guidTask", att_err, 99)
        sun_point = locationPointing.locationPointing()
        sun_point.ModelTag = "sunPoint"
        sun_point.pHat_B = list(p.panel_normal_b)
        sun_point.scAttInMsg.subscribeTo(nav.attOutMsg)
        sun_point.scTransInMsg.subscribeTo(nav.transOutMsg)
        sun_point.celBodyInMsg.subscribeTo(self.sun_ephem_msg)
        sun_point.useBoresightRateDamping = 1
        sim.AddModelToTask("guidTask", sun_point, 98)
        self.hill, self.nadir_error, self.sun_point = hill, att_err, sun_point

    def _build_desaturation(self) -> None:
        """Vehicle configuration message and the thruster momentum-dumping chain."""
        p, sim, rw, thr = self.params, self.sim, self.rw, self.thr
        # Vehicle configuration for the flight software
        veh = messaging.VehicleConfigMsgPayload()
        veh.ISCPntB_B = p.inertia_kg_m2.flatten().tolist()
        veh.massSC = p.mass_kg
        self.veh_config_msg = messaging.VehicleConfigMsg().write(veh)

        # Desaturation chain
        mom = thrMomentumManagement.thrMomentumManagement()
        mom.ModelTag = "thrMomentumManagement"
        mom.hs_min = p.hs_min_nms
        mom.rwSpeedsInMsg.subscribeTo(rw.rwSpeedOutMsg)
        mom.rwConfigDataInMsg.subscribeTo(self.rw_config_msg)
        sim.AddModelToTask("desatTask", mom, 100)
        fmap = thrForceMapping.thrForceMapping()
        fmap.ModelTag = "thrForceMapping"
        fmap.cmdTorqueInMsg.subscribeTo(mom.deltaHOutMsg)
        fmap.thrConfigInMsg.subscribeTo(self.thr_config_msg)
        fmap.vehConfigInMsg.subscribeTo(self.veh_config_msg)
        fmap.controlAxes_B = np.eye(3).flatten().tolist()
        fmap.thrForceSign = 1
        fmap.angErrThresh = 3.15  # > pi: accept any mapping (Basilisk momentum-dump example)
        sim.AddModelToTask("desatTask", fmap, 99)
        dump = thrMomentumDumping.thrMomentumDumping()
        dump.ModelTag = "thrMomentumDumping"
        dump.deltaHInMsg.subscribeTo(mom.deltaHOutMsg)
        dump.thrusterImpulseInMsg.subscribeTo(fmap.thrForceCmdOutMsg)
        dump.thrusterConfInMsg.subscribeTo(self.thr_config_msg)
        dump.maxCounterValue = p.desat_wait_periods
        dump.thrMinFireTime = p.thruster_min_fire_s
        sim.AddModelToTask("desatTask", dump, 98)
        thr.cmdsInMsg.subscribeTo(dump.thrusterOnTimeOutMsg)
        self.momentum_mgmt, self.force_mapping, self.dumping = mom, fmap, dump

    def _build_control(self) -> None:
        """``mrpFeedback`` attitude control and the wheel motor-torque mapping."""
        p, sim, rw, att_err = self.params, self.sim, self.rw, self.nadir_error
        ctrl = mrpFeedback.mrpFeedback()
        ctrl.ModelTag = "mrpFeedback"
        ctrl.K = p.mrp_k_nm
        ctrl.P = p.mrp_p_nms
        ctrl.Ki = -1.0  # integral feedback off
        ctrl.integralLimit = 0.0
        ctrl.guidInMsg.subscribeTo(att_err.attGuidOutMsg)
        ctrl.vehConfigInMsg.subscribeTo(self.veh_config_msg)
        ctrl.rwParamsInMsg.subscribeTo(self.rw_config_msg)
        ctrl.rwSpeedsInMsg.subscribeTo(rw.rwSpeedOutMsg)
        sim.AddModelToTask("ctrlTask", ctrl, 100)
        motor = rwMotorTorque.rwMotorTorque()
        motor.ModelTag = "rwMotorTorque"
        motor.controlAxes_B = np.eye(3).flatten().tolist()
        motor.vehControlInMsg.subscribeTo(ctrl.cmdTorqueOutMsg)
        motor.rwParamsInMsg.subscribeTo(self.rw_config_msg)
        sim.AddModelToTask("ctrlTask", motor, 99)
        rw.rwMotorCmdInMsg.subscribeTo(motor.rwMotorTorqueOutMsg)
        self.control, self.motor = ctrl, motor

    def _build_recorders(self) -> None:
        """One recorder per ``fsw_dt_s`` sample: failure checks and the optional trace."""
        sim, bat, rw, nav = self.sim, self.battery, self.rw, self.nav
        att_err, sun_point = self.nadir_error, self.sun_point
        ecl, panel = self.eclipse, self.panel
        self._rec_bat = bat.batPowerOutMsg.recorder()
        self._rec_rw = rw.rwSpeedOutMsg.recorder()
        self._rec_nav = nav.attOutMsg.recorder()
        self._rec_nadir = att_err.attGuidOutMsg.recorder()
        self._rec_sun = sun_point.attGuidOutMsg.recorder()
        self._rec_ecl = ecl.eclipseOutMsgs[0].recorder()
        self._rec_panel = panel.nodePowerOutMsg.recorder()
        self._recorders = (
            self._rec_bat,
            self._rec_rw,
            self._rec_nav,
            self._rec_nadir,
            self._rec_sun,
            self._rec_ecl,
            self._rec_panel,
        )
        for k, rec in enumerate(self._recorders):
            sim.AddModelToTask("recTask", rec, 100 - k)

    # -- helpers ---------------------------------------------------------------------------
    def _write_sun(self, t_s: float) -> None:
        r_sun = sun_position_m(self._epoch_jd + t_s / 86400.0)
        state = messaging.SpicePlanetStateMsgPayload()
        state.PlanetName = "sun"
        state.PositionVector = r_sun.tolist()
        state.J20002Pfix = np.eye(3).tolist()
        self.sun_spice_msg.write(state, _ns(t_s))
        ephem = messaging.EphemerisMsgPayload()
        ephem.r_BdyZero_N = r_sun.tolist()
        ephem.sigma_BN = [0.0, 0.0, 0.0]
        self.sun_ephem_msg.write(ephem, _ns(t_s))
        self._r_sun_n_m = r_sun

    def _set_mode(self, mode: int) -> None:
        now = self.sim.TotalSim.CurrentNanos
        if mode == 0:
            self.control.guidInMsg.subscribeTo(self.nadir_error.attGuidOutMsg)
        else:
            self.control.guidInMsg.subscribeTo(self.sun_point.attGuidOutMsg)
        if mode == 2:
            # A fresh dump request per desaturation decision (thrMomentumManagement computes
            # Delta H on its first update after Reset).
            self.momentum_mgmt.Reset(now)
            self.force_mapping.Reset(now)
            self.dumping.Reset(now)
            # thrMomentumDumping ignores a Delta H message written at the time of the last one
            # it read; after a reset the clock restarts, so a new episode's first request can
            # carry exactly that time stamp and would be skipped. Forget it.
            self.dumping.lastDeltaHInMsgTime = 0
            self.sim.enableTask("desatTask")
        else:
            self.sim.disableTask("desatTask")
        self._select_dynamics(mode == 2)
        self._mode = mode

    @property
    def time_s(self) -> float:
        """Simulated time since the last reset [s]."""
        return self.sim.TotalSim.CurrentNanos * 1e-9

    # -- public API --------------------------------------------------------------------------
    def reset(self, ic: LEOInitialCondition) -> dict[str, Any]:
        """Re-initialise the simulation at t = 0 from ``ic``; returns the state summary."""
        p = self.params
        p.check_initial_condition(ic)  # beyond a failure limit: refused, not failed at t = 1 s
        oe = orbitalMotion.ClassicElements()
        oe.a = ic.sma_km * 1e3
        oe.e = ic.ecc
        oe.i = math.radians(ic.inc_deg)
        oe.Omega = math.radians(ic.raan_deg)
        oe.omega = math.radians(ic.argp_deg)
        oe.f = math.radians(ic.true_anomaly_deg)
        r_n, v_n = orbitalMotion.elem2rv(p.mu_earth_m3_s2, oe)
        self.sc.hub.r_CN_NInit = [[float(x)] for x in r_n]
        self.sc.hub.v_CN_NInit = [[float(x)] for x in v_n]
        self.sc.hub.sigma_BNInit = [[float(x)] for x in ic.sigma_bn]
        self.sc.hub.omega_BN_BInit = [[float(x)] for x in ic.omega_bn_rad_s]
        for i in range(3):
            self.rw.ReactionWheelData[i].Omega = ic.wheel_speed_rpm[i] * RPM_TO_RAD_S
        self.battery.storedCharge_Init = ic.stored_charge_wh * 3600.0
        self._write_sun(0.0)
        self.sim.disableTask("desatTask")
        self._select_dynamics(False)
        self.control.guidInMsg.subscribeTo(self.nadir_error.attGuidOutMsg)
        previous = bskLogging.getDefaultLogLevel()
        bskLogging.setDefaultLogLevel(bskLogging.BSK_ERROR)
        try:
            self.sim.InitializeSimulation()
        finally:
            bskLogging.setDefaultLogLevel(previous)
        self._initialized = True
        self._mode = -1
        self._step_count = 0
        # One zero-length execution publishes every module's outputs at t = 0.
        self.sim.ConfigureStopTime(0)
        self.sim.ExecuteSimulation()
        for rec in self._recorders:
            rec.clear()
        out = self._summary()
        out.update(reward=0.0, failed=False, failure_reason="")
        return out

    def step(self, mode: int) -> dict[str, Any]:
        """Advance one decision interval (``decision_dt_s``) in ``mode``; returns the summary.

        Besides the state summary it holds ``reward`` (paper Eq. 18, -1 on failure),
        ``failed`` and ``failure_reason`` (``""``, ``"battery_empty"``, ``"wheel_overspeed"``).
        """
        if not self._initialized:
            raise RuntimeError("call reset() before step()")
        if mode not in (0, 1, 2):
            raise ValueError(f"mode={mode!r}: must be 0 (science), 1 (charge) or 2 (desat)")
        p = self.params
        for rec in self._recorders:
            rec.clear()
        self._write_sun(self.time_s)
        self._set_mode(mode)
        stop = self.sim.TotalSim.CurrentNanos + _ns(p.decision_dt_s)
        self.sim.ConfigureStopTime(stop)
        self.sim.ExecuteSimulation()
        self._step_count += 1

        out = self._summary()
        charge_wh = np.asarray(self._rec_bat.storageLevel) / 3600.0
        wheels_rpm = np.asarray(self._rec_rw.wheelSpeeds)[:, :3] / RPM_TO_RAD_S
        failure = ""
        if charge_wh.size and charge_wh.min() <= 0.0:
            failure = FAILURE_BATTERY
        elif wheels_rpm.size and np.abs(wheels_rpm).max() > p.wheel_speed_limit_rpm:
            failure = FAILURE_WHEEL
        if failure:
            reward = -1.0
        elif mode == 0:
            s = out["sigma_BR_nadir"]
            reward = 1.0 / (1.0 + float(s @ s)) / p.n_decisions
        else:
            reward = 0.0
        out.update(
            reward=reward,
            failed=bool(failure),
            failure_reason=failure,
            mode=mode,
            decision=self._step_count,
        )
        if self.record_trace:
            sigma_rec = self._rec_nadir.sigma_BR if mode == 0 else self._rec_sun.sigma_BR
            out["trace"] = {
                "time_s": np.asarray(self._rec_bat.times()) * 1e-9,
                "stored_charge_wh": charge_wh,
                "wheel_speed_rpm": wheels_rpm,
                "sigma_BR_norm": np.linalg.norm(np.asarray(sigma_rec), axis=1),
                "sigma_BR_nadir_norm": np.linalg.norm(np.asarray(self._rec_nadir.sigma_BR), axis=1),
                "omega_BN_norm_rad_s": np.linalg.norm(np.asarray(self._rec_nav.omega_BN_B), axis=1),
                "shadow_factor": np.asarray(self._rec_ecl.shadowFactor),
                "power_generated_w": np.asarray(self._rec_panel.netPower),
            }
        return out

    def _summary(self) -> dict[str, Any]:
        sc_state = self.sc.scStateOutMsg.read()
        sigma_bn = np.array(sc_state.sigma_BN)
        sigma_nadir = np.array(self.nadir_error.attGuidOutMsg.read().sigma_BR)
        if self._mode in (1, 2):
            sigma_br = np.array(self.sun_point.attGuidOutMsg.read().sigma_BR)
        else:
            sigma_br = sigma_nadir
        shadow = float(self.eclipse.eclipseOutMsgs[0].read().shadowFactor)
        return {
            "time_s": self.time_s,
            "r_BN_N_m": np.array(sc_state.r_BN_N),
            "v_BN_N_m_s": np.array(sc_state.v_BN_N),
            "sigma_BN": sigma_bn,
            "sigma_BR": sigma_br,
            "sigma_BR_nadir": sigma_nadir,
            "omega_BN_rad_s": np.array(sc_state.omega_BN_B),
            "wheel_speed_rpm": np.array(self.rw.rwSpeedOutMsg.read().wheelSpeeds[:3])
            / RPM_TO_RAD_S,
            "stored_charge_wh": float(self.battery.batPowerOutMsg.read().storageLevel) / 3600.0,
            "shadow_factor": shadow,
            "eclipse": float(shadow < 0.5),
            "power_generated_w": float(self.panel.nodePowerOutMsg.read().netPower),
            "sun_direction_N": self._r_sun_n_m / np.linalg.norm(self._r_sun_n_m),
        }
