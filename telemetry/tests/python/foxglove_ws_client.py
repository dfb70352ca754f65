"""A Foxglove WebSocket client written from the v1 protocol's
specification (serverInfo, advertise with inline schemas, subscribe, binary
MessageData): connects, reads the server's channel
advertisements, subscribes to the pose and ray channels of one stream,
decodes each message with protobuf classes built from the advertised
schemas (FileDescriptorSets), and prints one JSON summary.

usage: foxglove_ws_client.py URL STREAM_KEY SECONDS
"""
import base64
import json
import struct
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

url, key, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
wanted = {f"{key}/pose": 1, f"{key}/rays": 2}
channels = {}
server_info = None

# The foxglove crate 0.30 negotiates the v1 protocol as `foxglove.sdk.v1`
# (its newer `v1.1` references a schema table instead of inline schemas);
# it refuses a client offering only the older name `foxglove.websocket.v1`
# with HTTP 400. Offer both v1 names; the server picks.
with connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=10, max_size=None) as ws:
    negotiated = ws.subprotocol
    deadline = time.monotonic() + 20
    # Advertisements come when the server's channels appear (the first
    # telemetry of a stream); wait for both wanted topics.
    while not all(t in {c["topic"] for c in channels.values()} for t in wanted):
        if time.monotonic() > deadline:
            raise SystemExit(f"no advertisement of {sorted(wanted)} within 20 s; saw {sorted(c['topic'] for c in channels.values())}")
        frame = ws.recv(timeout=20)
        if isinstance(frame, bytes):
            continue
        msg = json.loads(frame)
        if msg["op"] == "serverInfo":
            server_info = msg
        elif msg["op"] == "advertise":
            for c in msg["channels"]:
                channels[c["id"]] = c
        elif msg["op"] == "unadvertise":
            for cid in msg["channelIds"]:
                channels.pop(cid, None)

    classes = {}
    subscriptions = []
    for cid, c in channels.items():
        if c["topic"] in wanted:
            files = list(descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(c["schema"])).file)
            pool = descriptor_pool.DescriptorPool()
            # Dependencies first, whatever order the set lists them in.
            added = set()
            while files:
                ready = [f for f in files if all(d in added for d in f.dependency)]
                if not ready:
                    raise SystemExit(f"{c['topic']}: schema files with unmet dependencies: {[f.name for f in files]}")
                for f in ready:
                    pool.Add(f)
                    added.add(f.name)
                    files.remove(f)
            sub = wanted[c["topic"]]
            classes[sub] = (c["topic"], message_factory.GetMessageClass(pool.FindMessageTypeByName(c["schemaName"])))
            subscriptions.append({"id": sub, "channelId": cid})
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    received = {topic: [] for topic in wanted}
    start = None
    while True:
        now = time.monotonic()
        if start is not None and now - start >= seconds:
            break
        if now > deadline + seconds:
            break
        frame = ws.recv(timeout=10)
        if not isinstance(frame, bytes):
            continue
        if frame[0] != 0x01:  # MessageData
            continue
        sub, log_time = struct.unpack_from("<IQ", frame, 1)
        topic, cls = classes[sub]
        m = cls.FromString(frame[13:])
        if start is None:
            start = time.monotonic()
        if topic.endswith("/pose"):
            p = m.pose.position
            item = {"wall": time.monotonic(), "log_time": log_time, "frame_id": m.frame_id,
                    "stamp": [m.timestamp.seconds, m.timestamp.nanos], "position": [p.x, p.y, p.z]}
        else:
            item = {"wall": time.monotonic(), "log_time": log_time, "frame_id": m.frame_id,
                    "point_stride": m.point_stride, "fields": [f.name for f in m.fields], "bytes": len(m.data)}
        received[topic].append(item)

out = {"server_name": server_info and server_info.get("name"), "subprotocol": negotiated,
       "advertised": sorted([c["topic"], c["schemaName"], c["encoding"], c.get("schemaEncoding") or ""] for c in channels.values()),
       "streams": {}}
for topic, items in received.items():
    span = items[-1]["wall"] - items[0]["wall"] if len(items) > 1 else 0.0
    log_span = (items[-1]["log_time"] - items[0]["log_time"]) / 1e9 if len(items) > 1 else 0.0
    out["streams"][topic] = {"count": len(items), "rate_wall": (len(items) - 1) / span if span else 0.0,
                             "rate_log_time": (len(items) - 1) / log_span if log_span else 0.0,
                             "samples": items[:20]}
print(json.dumps(out))
