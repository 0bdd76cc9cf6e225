"""The live-camera section of BENCHMARKS.md, from docs/bench/genicam-streaming.json
(what scripts/bench-genicam measured); scripts/benchmarks and scripts/bench-genicam
both call it, so the file is never typed by hand."""
import json
import os

PATH = "docs/bench/genicam-streaming.json"
START, END = "<!-- genicam-streaming -->", "<!-- /genicam-streaming -->"


def section():
    if not os.path.exists(PATH):
        return ""
    d = json.load(open(PATH))
    m = d["machine"]
    out = [START, "## Live camera: aravis' fake GigE Vision camera, 512x424 Mono16", "",
           f"Made by `scripts/bench-genicam` ({m['cpu']}, {m['logical_cpus']} logical CPUs; commit {m['commit']}, {m['date']}): "
           f"`run --source genicam:… --seconds {d['seconds']} --galil model --backend cpu` with the fake camera "
           "(`arv-fake-gv-camera-0.8`) on loopback, on the same cores. `dropped for lack of time` = frames passed "
           "over because a newer one waited (`stale`) + frames that found no free buffer (frame-id gaps while aravis "
           "counts underruns); `lost in transport` = the other gaps (failed buffers among them); `camera sent /s` = "
           "the frames it numbered over the run's seconds. Content: `flat` = the camera's ramp scaled "
           "to 6.5 mm of relief 1.3 m away (the soil plane and nothing on it); `ramp` = the ramp as 0-6.5 m "
           "of depth (a saw-tooth surface, every point a candidate).", "",
           "| content | frame rate set | camera sent /s | engine processed /s | dropped for lack of time | lost in transport | engine median ms | engine p99 ms | seconds |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in d["rows"]:
        out.append(f"| {r['content']} | {r['rate']:g} | {r['camera_fps']:.1f} | {r['engine_fps']:.1f} | {r['lack_of_time']} | {r['transport']} | "
                   f"{r['engine_ms_median']:.2f} | {r['engine_ms_p99']:.2f} | {r['seconds']:.1f} |")
    out += ["", END]
    return "\n".join(out)


def update(path="BENCHMARKS.md"):
    text = open(path).read() if os.path.exists(path) else "# Benchmarks\n"
    if START in text:
        head, rest = text.split(START, 1)
        tail = rest.split(END, 1)[1] if END in rest else ""
        text = head.rstrip("\n") + "\n\n" + section() + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section() + "\n"
    open(path, "w").write(text)


if __name__ == "__main__":
    update()
