"""Side by side, the default scenario (BENCHMARKS.md, "Live view"):

    python3 foxglove/measure.py record BEFORE AFTER   # two caging binaries: run.mcap size and
                                                      # the recorder's CPU per simulated second
    python3 foxglove/measure.py live CAGING           # realtime, without and with --live and a
                                                      # client subscribed to every channel

Each run is interleaved with its counterpart, twice; one JSON line per run: size, the launcher's
and its recorder threads' CPU per simulated second (from cpu.json), the agents' wake lateness
p50/p99 and overruns (from report.json), what the live client received. Run folders go to /tmp
and are deleted.
"""
import json, os, subprocess, sys, shutil

CLIENT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "live_client.py")

def run(name, binary, mode, live=None, reps_tag=""):
    out = f"/tmp/fxm-{name}-{mode}{'-live' if live else ''}{reps_tag}"
    shutil.rmtree(out, ignore_errors=True)
    cmd = ["nice", "-n", "10", binary, "run", "--quiet", "--out", out]
    if mode == "lockstep":
        cmd += ["--mode", "lockstep"]
    client = None
    if live:
        cmd += ["--live", f"127.0.0.1:{live}"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if live:
        client = subprocess.Popen(["python3", CLIENT, str(live), "120"], stdout=subprocess.PIPE)
    _, err = p.communicate()
    client_out = client.communicate()[0].decode().strip() if client else ""
    r = json.load(open(f"{out}/report.json"))
    c = json.load(open(f"{out}/cpu.json"))
    launcher = next(x for x in c["processes"] if x["name"] == "launcher")
    threads = {}
    for t in launcher["threads"]:
        threads[t["name"]] = threads.get(t["name"], 0) + t["user_s"] + t["system_s"]
    sim = r["sim_time_s"]
    agents = r["agents"]
    row = {
        "name": name, "mode": mode, "live": bool(live), "outcome": r["outcome"],
        "sim_s": sim, "wall_s": round(r["wall_time_s"], 2),
        "mcap_bytes": os.path.getsize(f"{out}/run.mcap"),
        "mcap_kb_per_sim_s": round(os.path.getsize(f"{out}/run.mcap") / 1000 / sim, 1),
        "recorder_ms_per_sim_s": round(1000 * threads.get("recorder", 0) / sim, 1),
        "launcher_ms_per_sim_s": round(1000 * (launcher["user_s"] + launcher["system_s"]) / sim, 1),
        "launcher_threads": {k: round(v, 2) for k, v in threads.items()},
        "wake_late_p50_us": [a["wake_late_us"]["p50"] for a in agents],
        "wake_late_p99_us": [a["wake_late_us"]["p99"] for a in agents],
        "overruns": [a["overruns"] for a in agents],
        "client": client_out,
    }
    print(json.dumps(row), flush=True)
    shutil.rmtree(out, ignore_errors=True)
    return row

what = sys.argv[1]
if what == "record":
    binaries = {"before": sys.argv[2], "after": sys.argv[3]}
    for rep in range(2):
        for mode in ["lockstep", "realtime"]:
            for name, binary in binaries.items():
                run(name, binary, mode, reps_tag=f"-{rep}")
elif what == "live":
    for rep in range(2):
        run("no-live", sys.argv[2], "realtime", reps_tag=f"-{rep}")
        run("live", sys.argv[2], "realtime", live=18765 + rep, reps_tag=f"-{rep}")
else:
    sys.exit(__doc__)
