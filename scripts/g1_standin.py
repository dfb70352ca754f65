#!/usr/bin/env python3
"""A Unitree G1 stand-in on Unitree's own Python SDK (unitree_sdk2py).

In the spirit of unitree_mujoco's bridge: steps the menagerie G1 mesh model
in MuJoCo at 500 Hz from the PD targets of each `rt/lowcmd` (LowCmd_, its
CRC checked with the SDK's own CRC utility) and publishes `rt/lowstate`
(LowState_: IMU quaternion and gyro, motor q/dq/tau, CRC) at 500 Hz. For
lpnav's deploy it also plays the two drivers a stock G1 lacks: the ToF
grids (`rt/lpnav/tof`, cast with mj_ray from the geometry `lpnav describe
rays` prints) and odometry (`rt/lpnav/odom`, the simulation's truth).

Until the first command arrives the robot hangs in a virtual gantry (the
keyframe pose held by the model's own position servos), as a G1 waits on
its stand before debug mode; after that only the commanded PD acts.

At exit it writes a JSON report (--report): commands received, bad CRCs,
damping commands, the latency from each LowState to the LowCmd answering it
(lpnav writes the answered tick into reserve[0]), the pelvis height range.

Usage (both ends in one network namespace or on one robot network):
    g1_standin.py --domain 1 --scene .deps/assets/unitree_g1/scene.xml \
        --rays rays.json --duration 8 --report report.json
"""
import argparse
import ctypes
import json
import math
import struct
import sys
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, uint32
from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelPublisher, ChannelSubscriber
from unitree_sdk2py.idl.default import unitree_hg_msg_dds__LowState_
from unitree_sdk2py.idl.unitree_hg.msg.dds_ import LowCmd_, LowState_
from unitree_sdk2py.utils.crc import CRC

MOTORS = 35


@dataclass
@final
class TofFrame_(IdlStruct, typename="lpnav.msg.dds_.TofFrame_"):
    sequence: uint32
    ranges_m: array[float32, 192]


@dataclass
@final
class Odometry_(IdlStruct, typename="lpnav.msg.dds_.Odometry_"):
    position: array[float32, 3]
    lin_vel_body: array[float32, 3]


# LowState_ on the wire, little endian, every member at its natural
# alignment (none is wider than 4 bytes). XCDR1: no padding at a struct's
# end, unlike the C layout the CRC uses, so the first motor's mode follows
# the IMU's int16 temperature with one byte of padding, not three. XCDR2:
# the array of 35 motor structs is preceded by a DHEADER, its byte length.
LOWSTATE_MOTORS_AT = 19  # values before motor_state: 2 + 1 + 1 + 1 + 13 + 1
LOWSTATE_XCDR1 = "<2I2B2xI13fh" + "B1x4f2hf7I" + "B3x4f2hf7I" * 34 + "40B5I"
LOWSTATE_XCDR2 = "<2I2B2xI13fh" + "2xI" + "B3x4f2hf7I" * 35 + "40B5I"
LOWSTATE_MOTORS_BYTES = 35 * struct.calcsize("<B3x4f2hf7I")


def quantile(values, q):
    if not values:
        return None
    v = sorted(values)
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


class StandIn:
    def __init__(self, args):
        self.args = args
        self.model = mujoco.MjModel.from_xml_path(args.scene)
        self.data = mujoco.MjData(self.model)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "stand")
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self.nu = self.model.nu
        if self.nu < args.motors:
            sys.exit(f"g1_standin: the model has {self.nu} actuators, fewer than --motors {args.motors}")
        self.qadr = [self.model.jnt_qposadr[self.model.actuator_trnid[i, 0]] for i in range(self.nu)]
        self.vadr = [self.model.jnt_dofadr[self.model.actuator_trnid[i, 0]] for i in range(self.nu)]
        # The gantry: the model's own position servos at the keyframe.
        self.gantry_gain = self.model.actuator_gainprm.copy()
        self.gantry_bias = self.model.actuator_biasprm.copy()
        self.keyframe_ctrl = self.data.ctrl.copy()
        self.pelvis = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
        self.imu_gyro = self.sensor_adr("imu-pelvis-angular-velocity")
        self.crc = CRC()
        self.lock = threading.Lock()
        self.command = None
        self.stats = {
            "commands": 0,
            "bad_crc": 0,
            "damping_commands": 0,
            "commanding_after_stop": 0,
            "first_damping_after_stop_ms": None,
            "latency_ms": [],
            "mode_machine_echoed": set(),
        }
        self.published = {}
        self.damping = False
        self.stop_at = None
        self.rays = json.load(open(args.rays)) if args.rays else None

    def sensor_adr(self, name):
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        return None if sid < 0 else self.model.sensor_adr[sid]

    def on_lowcmd(self, msg: LowCmd_):
        now = time.monotonic()
        with self.lock:
            self.stats["commands"] += 1
            if self.crc.Crc(msg) != msg.crc:
                # A real G1 drops it; so does the stand-in.
                self.stats["bad_crc"] += 1
                return
            self.stats["mode_machine_echoed"].add(msg.mode_machine)
            live = msg.motor_cmd[: self.args.motors]
            damping = all(m.kp == 0.0 for m in live) and any(m.kd > 0.0 for m in live)
            if damping:
                self.stats["damping_commands"] += 1
            self.damping = damping
            if self.stop_at is not None:
                if damping and self.stats["first_damping_after_stop_ms"] is None:
                    self.stats["first_damping_after_stop_ms"] = (now - self.stop_at) * 1e3
                elif not damping:
                    self.stats["commanding_after_stop"] += 1
            sent = self.published.get(msg.reserve[0])
            if sent is not None:
                self.stats["latency_ms"].append((now - sent) * 1e3)
            self.command = [(m.mode, m.q, m.dq, m.tau, m.kp, m.kd) for m in msg.motor_cmd[: self.nu]]

    def apply_command(self):
        with self.lock:
            cmd = self.command
        m, d = self.model, self.data
        if cmd is None:
            m.actuator_gainprm[:] = self.gantry_gain
            m.actuator_biasprm[:] = self.gantry_bias
            d.ctrl[:] = self.keyframe_ctrl
            return
        # Torque servos: tau = kp (q* - q) + kd (dq* - dq) + tau_ff, as the
        # G1's motor drivers compute it; the joints' actuatorfrcrange clips.
        m.actuator_gainprm[:, 0] = 1.0
        m.actuator_biasprm[:, :3] = 0.0
        m.actuator_ctrllimited[:] = 0
        for i, (mode, q, dq, tau, kp, kd) in enumerate(cmd):
            if mode == 0 or i >= self.args.motors:
                d.ctrl[i] = 0.0
                continue
            d.ctrl[i] = kp * (q - d.qpos[self.qadr[i]]) + kd * (dq - d.qvel[self.vadr[i]]) + tau

    def lowstate(self, tick):
        d = self.data
        # One message, refilled each tick: building the 35 nested structs
        # anew costs more than the physics step.
        if not hasattr(self, "_state"):
            self._state = unitree_hg_msg_dds__LowState_()
            # cyclonedds' writer calls sample.serialize(use_version_2=...).
            self._state.serialize = self.fast_serialize
        st = self._state
        st.tick = tick
        st.mode_machine = self.args.mode_machine
        q = d.xquat[self.pelvis]
        st.imu_state.quaternion = [float(v) for v in q]
        if self.imu_gyro is not None:
            st.imu_state.gyroscope = [float(v) for v in d.sensordata[self.imu_gyro : self.imu_gyro + 3]]
        else:
            st.imu_state.gyroscope = [float(v) for v in d.qvel[3:6]]
        for i in range(min(self.nu, self.args.motors)):
            ms = st.motor_state[i]
            ms.mode = 1
            ms.q = float(d.qpos[self.qadr[i]])
            ms.dq = float(d.qvel[self.vadr[i]])
            ms.tau_est = float(d.actuator_force[i])
        st.crc = self.state_crc(st)
        return st

    def state_crc(self, st):
        """The SDK's CRC of a LowState_, fast enough for 500 Hz: the SDK's own
        struct layout and crc32_core, with numpy in place of its per-word
        Python loop (checked against CRC().Crc at start)."""
        fields = list(st.version) + [st.mode_pr, st.mode_machine, st.tick]
        imu = st.imu_state
        fields += list(imu.quaternion) + list(imu.gyroscope) + list(imu.accelerometer) + list(imu.rpy) + [imu.temperature]
        for m in st.motor_state:
            fields += [m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol, *m.sensor, m.motorstate, *m.reserve]
        fields += list(st.wireless_remote) + list(st.reserve) + [st.crc]
        packed = struct.pack(self.crc._CRC__packFmtHGLowState, *fields)
        words = np.frombuffer(packed, dtype="<u4")[:-1].copy()
        crc = self.crc.crc_lib.crc32_core(words.ctypes.data_as(ctypes.POINTER(ctypes.c_uint32)), len(words))
        # The same values in wire order, for `fast_serialize` (which adds
        # the CRC the message holds when it is written).
        self._state_fields = fields[:-1]
        return crc

    def fast_serialize(self, use_version_2=False, **kwargs):
        """`LowState_.serialize` for the state `lowstate` just filled:
        cyclonedds' generic encoder costs ~0.56 ms of the 2 ms tick, this
        ~0.02 ms. `check_fast_serialize` proved it byte for byte at start."""
        if kwargs:
            return LowState_.serialize(self._state, use_version_2=use_version_2, **kwargs)
        f, crc = self._state_fields, self._state.crc
        if use_version_2:
            at = LOWSTATE_MOTORS_AT
            return b"\x00\x07\x00\x00" + struct.pack(LOWSTATE_XCDR2, *f[:at], LOWSTATE_MOTORS_BYTES, *f[at:], crc)
        return b"\x00\x01\x00\x00" + struct.pack(LOWSTATE_XCDR1, *f, crc)

    def check_fast_serialize(self, st):
        for v2 in (False, True):
            reference = LowState_.serialize(st, use_version_2=v2)
            if self.fast_serialize(use_version_2=v2) != reference:
                sys.exit(f"g1_standin: the fast LowState encoding (XCDR{2 if v2 else 1}) disagrees with cyclonedds' own")

    def tof_frame(self, seq):
        ranges = [math.inf] * 192
        if self.rays is not None and self.rays.get("floor_returns"):
            d = self.data
            rot = d.xmat[self.pelvis].reshape(3, 3)
            pos = d.xpos[self.pelvis]
            geomid = np.zeros(1, dtype=np.int32)
            # Group 0 only: the floor and any world boxes, never the robot.
            groups = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
            k = 0
            for g in self.rays["groups"]:
                origin = pos + rot @ np.array(g["origin_base"])
                for direction in g["dirs_base"]:
                    dist = mujoco.mj_ray(self.model, d, origin, rot @ np.array(direction), groups, 1, -1, geomid)
                    ranges[k] = dist if 0 <= dist <= self.rays["range_m"] else math.inf
                    k += 1
        return TofFrame_(sequence=seq, ranges_m=ranges)

    def run(self):
        a = self.args
        probe = self.lowstate(7)
        if self.crc.Crc(probe) != probe.crc:
            sys.exit("g1_standin: the fast LowState CRC disagrees with the SDK's CRC().Crc")
        self.check_fast_serialize(probe)
        ChannelFactoryInitialize(a.domain, a.interface)
        sub = ChannelSubscriber("rt/lowcmd", LowCmd_)
        sub.Init(self.on_lowcmd, 10)
        state_pub = ChannelPublisher("rt/lowstate", LowState_)
        state_pub.Init()
        tof_pub = ChannelPublisher("rt/lpnav/tof", TofFrame_)
        tof_pub.Init()
        odom_pub = ChannelPublisher("rt/lpnav/odom", Odometry_)
        odom_pub.Init()
        dt = self.model.opt.timestep
        substeps = max(1, round(0.002 / dt))
        tof_every = max(1, round(500 / (self.rays["update_hz"] if self.rays else 12.0)))
        start = time.monotonic()
        tick, published, behind, bad_states, bad_states_commanded = 0, 0, 0, 0, 0
        heights = []
        gaps, last_sent_at = [], None
        fell_at = None
        commanded_heights = []
        first_command_at = None
        print(f"g1_standin: domain {a.domain}, {self.nu} actuators, {a.motors} motors reported, mode_machine {a.mode_machine}", flush=True)
        while True:
            now = time.monotonic()
            elapsed = now - start
            if elapsed >= a.duration:
                break
            if first_command_at is None and self.command is not None:
                first_command_at = elapsed
            for _ in range(substeps):
                self.apply_command()
                mujoco.mj_step(self.model, self.data)
            tick += 1
            heights.append(float(self.data.xpos[self.pelvis][2]))
            if self.command is not None and not self.damping:
                commanded_heights.append(heights[-1])
            if fell_at is None and heights[-1] < 0.5:
                fell_at = elapsed
            silent = a.stop_publishing_after is not None and elapsed >= a.stop_publishing_after
            if silent and self.stop_at is None:
                with self.lock:
                    self.stop_at = time.monotonic()
                print(f"g1_standin: stopped publishing at {elapsed:.2f} s", flush=True)
            if not silent:
                self.published[tick] = time.monotonic()
                self.published.pop(tick - 2000, None)
                state = self.lowstate(tick)
                if a.bad_state_crc_every and tick % a.bad_state_crc_every == 0:
                    # A corrupted frame on the wire: the deploy must drop it.
                    state.crc ^= 0x1
                    bad_states += 1
                    if first_command_at is not None:
                        bad_states_commanded += 1
                state_pub.Write(state)
                published += 1
                sent_at = time.monotonic()
                if last_sent_at is not None and first_command_at is not None:
                    gaps.append((sent_at - last_sent_at) * 1e3)
                last_sent_at = sent_at
                if tick % 5 == 0:
                    d = self.data
                    rot = d.xmat[self.pelvis].reshape(3, 3)
                    vel_body = rot.T @ d.qvel[0:3]
                    odom_pub.Write(Odometry_(position=[float(v) for v in d.xpos[self.pelvis]], lin_vel_body=[float(v) for v in vel_body]))
                if tick % tof_every == 0:
                    tof_pub.Write(self.tof_frame(tick // tof_every))
            # Real time: the next 2 ms tick (a late tick runs at once).
            wait = start + tick * 0.002 - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            else:
                behind += 1
        with self.lock:
            s = dict(self.stats)
        lat = s.pop("latency_ms")
        s["mode_machine_echoed"] = sorted(s["mode_machine_echoed"])
        s.update(
            {
                "states_published": published,
                "states_with_bad_crc": bad_states,
                # Sent after the first LowCmd: the deploy was listening.
                "states_with_bad_crc_commanded": bad_states_commanded,
                "ticks": tick,
                "ticks_late": behind,
                # Wall time between two LowStates published while commanded:
                # what the deploy's silence limit is measured against.
                "state_gap_ms_p99": quantile(gaps, 0.99),
                "state_gap_ms_max": max(gaps) if gaps else None,
                "seconds": time.monotonic() - start,
                "pelvis_height_min": min(heights) if heights else None,
                "fell_at_s": fell_at,
                "pelvis_height_min_commanded": min(commanded_heights) if commanded_heights else None,
                "commanded_seconds": len(commanded_heights) * 0.002,
                "first_command_at_s": first_command_at,
                "pelvis_height_final": heights[-1] if heights else None,
                "latency_ms_median": quantile(lat, 0.5),
                "latency_ms_p99": quantile(lat, 0.99),
                "latency_samples": len(lat),
            }
        )
        print("g1_standin: " + json.dumps(s), flush=True)
        if a.report:
            with open(a.report, "w") as f:
                json.dump(s, f, indent=2)


def main():
    # The 500 Hz loop holds the GIL most of the time; a short switch
    # interval lets the DDS callback thread take each LowCmd promptly (the
    # damping latency it reports is measured there).
    sys.setswitchinterval(0.0002)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domain", type=int, default=1, help="DDS domain (unitree_mujoco uses 1)")
    p.add_argument("--interface", default="lo", help="network interface for CycloneDDS")
    p.add_argument("--scene", required=True, help="MuJoCo scene with the menagerie G1 (scene.xml)")
    p.add_argument("--rays", help="ray geometry JSON from `lpnav describe rays`")
    p.add_argument("--duration", type=float, default=10.0, help="seconds to run")
    p.add_argument("--stop-publishing-after", type=float, help="go silent (keep listening) after this many seconds")
    p.add_argument("--mode-machine", type=int, default=15, help="reported G1 variant (11-16: 29-DoF, 4/10: 23-DoF)")
    p.add_argument("--motors", type=int, default=29, help="motors reported live (23 for a 23-DoF G1)")
    p.add_argument("--bad-state-crc-every", type=int, default=0, help="publish every Nth LowState with a wrong CRC")
    p.add_argument("--report", help="write the JSON report here")
    StandIn(p.parse_args()).run()


if __name__ == "__main__":
    main()
