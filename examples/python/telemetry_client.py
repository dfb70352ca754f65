"""Print live lpnav telemetry from Python (needs only `eclipse-zenoh==1.10.2`).

    python telemetry_client.py [--connect tcp/127.0.0.1:7448] [--key 'lpnav/*/telemetry/**'] [--count N]

Each sample is an lpnav envelope (see lpnav-proto, module `envelope`):

    bytes 0..4   magic b"LPNV"
    bytes 4..6   schema version, u16 little-endian (SCHEMA_VERSIONS below)
    byte  6      kind tag (5 = Telemetry; 1 trajectory, 2 demo, 3 weights,
                 4 episode stats, 6 actor hello, 7 nav goal, 8 curriculum)
    byte  7      reserved, 0
    then bincode 2.0 "standard" (little-endian, varint integers) of
      Header {run_id: str, sender_id: str, seq: u64, timestamp_ns: u64}
      and of the body. Varint: a first byte < 251 is the value; 251, 252,
      253 announce a u16, u32, u64 (little-endian) that follows. Strings and
      vectors: varint length, then the items. f32/f64: raw little-endian;
      bool: one byte; fixed arrays and structs: their fields in order.

The Telemetry body fields in order: time_s f64, step u64, base_pos 3f,
base_quat 4f (w,x,y,z), base_lin_vel 3f, base_ang_vel 3f, yaw f, cmd_goal /
cmd_planner / cmd_filtered 2f each (dpsi, speed), filter (braking ?, yaw_damped
?, speed_cap f, front_clearance f), rays vec<f> (192), goal_body 2f,
goal_world 2f, contact_brush ?, hard_collision ?, foot_contacts 2?,
backbone_version u64, planner_version u64, loop_compute_us f, loop_period_us
f, mode str. Multicast scouting is off: connect to the endpoint of a peer or
router (the local hub of `lpnav train` is tcp/127.0.0.1:7448).
"""
import argparse, json, struct, time
import zenoh


class Reader:
    def __init__(self, data, pos=0):
        self.data, self.pos = data, pos

    def take(self, fmt):
        vals = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += struct.calcsize("<" + fmt)
        return vals if len(vals) > 1 else vals[0]

    def varint(self):
        first = self.take("B")
        return first if first < 251 else self.take({251: "H", 252: "I", 253: "Q"}[first])

    def string(self):
        n = self.varint()
        self.pos += n
        return self.data[self.pos - n:self.pos].decode()


# lpnav_proto::SCHEMA_VERSION values whose envelope header and Telemetry
# encoding this client reads: 5 changed only EpisodeStats (each episode's
# layout family), so a telemetry reader takes 4 and 5 alike.
SCHEMA_VERSIONS = (4, 5)


def decode(data):
    if data[:4] != b"LPNV":
        raise ValueError("not an lpnav envelope (magic %r)" % data[:4])
    version = struct.unpack_from("<H", data, 4)[0]
    if version not in SCHEMA_VERSIONS:
        raise ValueError("lpnav schema version %d, this client reads %s" % (version, SCHEMA_VERSIONS))
    r = Reader(data, 8)
    out = {"kind": data[6], "run_id": r.string(), "sender_id": r.string(), "seq": r.varint(), "timestamp_ns": r.varint()}
    if out["kind"] == 5:
        t = out["telemetry"] = {"time_s": r.take("d"), "step": r.varint(), "base_pos": r.take("3f"), "base_quat": r.take("4f")}
        t.update(base_lin_vel=r.take("3f"), base_ang_vel=r.take("3f"), yaw=r.take("f"))
        t.update(cmd_goal=r.take("2f"), cmd_planner=r.take("2f"), cmd_filtered=r.take("2f"), filter=r.take("??ff"))
        t.update(rays=r.take("%df" % r.varint()), goal_body=r.take("2f"), goal_world=r.take("2f"), contacts=r.take("????"))
        t.update(backbone_version=r.varint(), planner_version=r.varint(), loop_us=r.take("2f"), mode=r.string())
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7448")
    ap.add_argument("--key", default="lpnav/*/telemetry/**")
    ap.add_argument("--count", type=int, default=0, help="stop after N messages (0: never)")
    args = ap.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        sub, seen = session.declare_subscriber(args.key), 0
        while args.count == 0 or seen < args.count:
            sample = sub.recv()
            msg = decode(sample.payload.to_bytes())
            msg["latency_ms"] = round((time.time_ns() - msg["timestamp_ns"]) / 1e6, 2)
            t = msg.pop("telemetry", None)
            if t is not None:
                msg.update(step=t["step"], mode=t["mode"], pos=[round(v, 3) for v in t["base_pos"]],
                           cmd_filtered=[round(v, 3) for v in t["cmd_filtered"]], nearest_ray=round(min(t["rays"]), 3))
            print(json.dumps({"key": str(sample.key_expr), **msg}), flush=True)
            seen += 1


if __name__ == "__main__":
    main()
