"""An independent walkvision client written from docs/protocol.md only.

Usage: python3 protocol_client.py tcp/127.0.0.1:PORT [ROBOT]

Subscribes to the robot state, walking status and liveliness, sends a footstep request,
and checks that the motion generator walks. Exit code 0 on success.
"""
import json
import sys
import time

import zenoh

endpoint = sys.argv[1]
ROBOT = sys.argv[2] if len(sys.argv) > 2 else "hrp2"

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")


def header(schema, seq):
    return {"schema": schema, "version": 1, "robot": ROBOT,
            "stamp_ns": time.time_ns(), "seq": seq}


def wait_for(pred, timeout):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.02)
    return False


with zenoh.open(conf) as session:
    latest = {}
    counts = {"state": 0, "status": 0}
    alive = set()

    def on_state(sample):
        latest["state"] = json.loads(sample.payload.to_bytes())
        counts["state"] += 1

    def on_status(sample):
        latest["status"] = json.loads(sample.payload.to_bytes())
        counts["status"] += 1

    def on_alive(sample):
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            alive.add(name)
        else:
            alive.discard(name)

    subs = [
        session.declare_subscriber(f"walkvision/{ROBOT}/state", on_state),
        session.declare_subscriber(f"walkvision/{ROBOT}/walk_status", on_status),
        session.liveliness().declare_subscriber(
            f"walkvision/{ROBOT}/alive/*", on_alive, history=True),
    ]
    assert wait_for(lambda: "status" in latest and latest["status"]["phase"] == "standing", 5.0), latest
    st = latest["state"]
    assert st["header"]["schema"] == "walkvision.RobotState", st["header"]
    assert st["header"]["version"] == 1
    q = st["q"]
    assert len(q) == 7 + 30, len(q)
    print("waist", q[:3], "quaternion (w,x,y,z)", q[3:7])
    assert wait_for(lambda: {"robot", "motion_generator"} <= alive, 3.0), alive

    steps = [{"foot": "right" if i % 2 == 0 else "left", "x": 0.2 * (i + 1),
              "y": -0.095 if i % 2 == 0 else 0.095, "yaw": 0.0} for i in range(2)]
    request = {"header": header("walkvision.FootstepRequest", 0),
               "mode": "append", "steps": steps}
    session.put(f"walkvision/{ROBOT}/footsteps", json.dumps(request, allow_nan=False),
                encoding=zenoh.Encoding.APPLICATION_JSON)
    assert wait_for(lambda: latest["status"]["phase"] == "walking", 2.0), latest["status"]
    print("status", latest["status"])
    assert wait_for(lambda: latest["status"]["steps_done"] >= 1, 3.0), latest["status"]
    n0 = counts["state"]
    time.sleep(0.5)
    rate = (counts["state"] - n0) / 0.5
    print(f"state rate {rate:.0f} Hz, status messages {counts['status']}")
    assert rate > 500, rate
    for s in subs:
        s.undeclare()
print("OK")
