#!/usr/bin/env python3
"""Runs the headless batch (addon/headless.py) as a Slurm job array. Standard library only.

    slurm_batch.py submit VIDEO_OR_FOLDER... [--list FILE] --out DIR [--tasks N] [--gpu [N]] [--partition P]
                   [--render] [--model M] [--preset P] [--set NAME=VALUE]... [--time T] [--mem M]
                   [--cpus-per-task C] [--max-parallel K] [--sbatch-arg ARG]... [--force] [--dry-run] [--wait]
    slurm_batch.py task DIR [--index I]     # what each array task runs (SLURM_ARRAY_TASK_ID by default)
    slurm_batch.py gather DIR               # DIR/report.csv and DIR/report.txt from the per-video summaries
    slurm_batch.py status DIR               # which videos are complete, failed or still to do

`submit` writes DIR/slurm/ (videos.txt: every video, in report order; todo.txt: those not complete yet;
config.json; job.sh, the array's script; gather.sh), submits `sbatch --array=0-(N-1) job.sh` and a gather
job with `--dependency=afterany:<array>`, so the report is written however the tasks end. Task i of N
animates todo[i], todo[i+N], ... with one `blender -b` (CUDA when --gpu, or when the node's `nvidia-smi -L`
lists a GPU; CPU otherwise) and writes, like the local batch, DIR/<stem>.blend, DIR/<stem>.csv and with
--render DIR/<stem>.mp4, plus the video's summary DIR/slurm/summaries/<stem>.json (headless --summary-dir),
written last and atomically. Its log is DIR/slurm/logs/<array job>_<task>.log.

A video is complete when its summary says "ok", is of the same video (same size and time), was made with
the same model, preset, --set values and interpolation, and its outputs (the .mp4 too where --render is
asked) are there. Running `submit` again with the same arguments submits only the videos that are not
complete (a failed or cancelled array resumes), and each task checks again before starting a video.

DIR, the videos, this repository, Blender and the native module must be on paths every node sees.
"""
import argparse
import csv
import io
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time

from sasltools.atomic import atomic_write_text

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEADLESS = os.path.join(ROOT, "addon", "headless.py")
TOOL = os.path.abspath(__file__)
VIDEO_EXTS = (".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".wmv", ".flv", ".y4m", ".ogv")
COLUMNS = ["video", "stem", "status", "frames", "processed", "faces", "fps", "seconds", "node", "job", "log", "error"]


class Usage(Exception):
    """A bad argument or a state in which the command cannot go on: one line, exit 2."""


def paths(out):
    s = os.path.join(out, "slurm")
    return {"slurm": s, "config": os.path.join(s, "config.json"), "videos": os.path.join(s, "videos.txt"),
            "todo": os.path.join(s, "todo.txt"), "job": os.path.join(s, "job.sh"), "gather": os.path.join(s, "gather.sh"),
            "jobs": os.path.join(s, "jobs.json"), "logs": os.path.join(s, "logs"),
            "summaries": os.path.join(s, "summaries"), "tasks": os.path.join(s, "tasks"),
            "report_csv": os.path.join(out, "report.csv"), "report_txt": os.path.join(out, "report.txt")}


def write_atomic(path, text, mode=None):
    atomic_write_text(path, text, mode)


def read_json(path, default=None):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return default


def read_list(path):
    with open(path) as f:
        return [ln.strip() for ln in f if ln.strip() and not ln.lstrip().startswith("#")]


def stem_of(video):
    return os.path.splitext(os.path.basename(video))[0]


def say(*parts):
    print(*parts, flush=True)


# ---------------------------------------------------------------------------------------------- completeness

def video_stat(video):
    try:
        st = os.stat(video)
        return {"video_size": st.st_size, "video_mtime": int(st.st_mtime)}
    except OSError:
        return {}


def expected_outputs(cfg, stem):
    out = {"csv": os.path.join(cfg["out"], stem + ".csv"), "blend": os.path.join(cfg["out"], stem + ".blend")}
    if cfg["render"]:
        out["mp4"] = os.path.join(cfg["out"], stem + ".mp4")
    return out


def completeness(video, cfg):
    """(True, why) when the video's outputs are complete for these settings; (False, why) otherwise."""
    stem = stem_of(video)
    rec = read_json(os.path.join(paths(cfg["out"])["summaries"], stem + ".json"))
    if rec is None:
        return False, "no summary yet"
    if rec.get("status") != "ok":
        return False, f"failed last time ({rec.get('error')})"
    if rec.get("video") != video:
        return False, f"its summary is of another video ({rec.get('video')})"
    for key in ("model", "preset", "set", "interpolation"):
        if rec.get(key) != cfg[key]:
            return False, f"made with another {key} ({rec.get(key)!r}, now {cfg[key]!r})"
    if cfg["render"] and not rec.get("render"):
        return False, "not rendered (--render asked now)"
    now = video_stat(video)
    if "video_size" in rec and now and (rec["video_size"], rec.get("video_mtime")) != (now["video_size"], now["video_mtime"]):
        return False, "the video changed since"
    for kind, path in expected_outputs(cfg, stem).items():
        try:
            if os.path.getsize(path) == 0:
                return False, f"{os.path.basename(path)} is empty"
        except OSError:
            return False, f"{os.path.basename(path)} is missing"
    return True, f"complete ({rec.get('frames')} frames, {rec.get('processed')} processed; {rec.get('finished')})"


# ---------------------------------------------------------------------------------------------- submit

def find_videos(inputs, lists, recursive):
    found = []
    for path in inputs + [v for lst in lists for v in read_list(lst)]:
        path = os.path.abspath(os.path.expanduser(path))
        if os.path.isdir(path):
            names = []
            for folder, dirs, files in os.walk(path):
                dirs[:] = sorted(d for d in dirs if not d.startswith(".")) if recursive else []
                names += [os.path.join(folder, f) for f in sorted(files)
                          if f.lower().endswith(VIDEO_EXTS) and not f.startswith(".")]
            if not names:
                raise Usage(f"no videos ({', '.join(VIDEO_EXTS)}) in the folder {path}")
            found += names
        elif os.path.exists(path):
            found.append(path)
        else:
            raise Usage(f"no such video or folder: {path}")
    seen, videos = set(), []
    for v in found:
        if v not in seen:
            seen.add(v)
            videos.append(v)
    if not videos:
        raise Usage("no videos given")
    stems = {}
    for v in videos:
        if stem_of(v) in stems:
            raise Usage(f"{stems[stem_of(v)]} and {v} would both write {stem_of(v)}.blend: rename one")
        stems[stem_of(v)] = v
    return videos


def active_jobs(p):
    """Jobs of earlier submissions to this folder that Slurm still has queued or running."""
    active = []
    for entry in read_json(p["jobs"], []):
        for key in ("array", "gather"):
            job = entry.get(key)
            if not job:
                continue
            r = subprocess.run(["squeue", "-h", "-j", str(job), "-o", "%i %T"], capture_output=True, text=True)
            if r.returncode == 0 and r.stdout.strip():
                active.append(f"{job} ({r.stdout.split()[1].lower()})")
    return active


def job_script(cfg, p, args):
    lines = ["#!/bin/bash",
             "# Written by tools/slurm_batch.py submit: each array task animates its share of todo.txt",
             "# (task i of N: lines i, i+N, ...); resubmit with the same submit command to resume.",
             f"#SBATCH --job-name={args.job_name}",
             f"#SBATCH --output={p['logs']}/%A_%a.log",
             "#SBATCH --open-mode=append",
             f"#SBATCH --chdir={cfg['out']}"]
    if args.partition:
        lines.append(f"#SBATCH --partition={args.partition}")
    if args.gpu:
        lines.append(f"#SBATCH --gres=gpu:{args.gpu}")
    for opt in ("time", "mem", "cpus_per_task"):
        if getattr(args, opt):
            lines.append(f"#SBATCH --{opt.replace('_', '-')}={getattr(args, opt)}")
    if cfg["native"]:
        lines.append(f"export SASL_NATIVE_PATH={shlex.quote(cfg['native'])}")
    lines.append(f"exec {shlex.quote(cfg['python'])} {shlex.quote(TOOL)} task {shlex.quote(cfg['out'])}")
    return "\n".join(lines) + "\n"


def gather_script(cfg, p, args):
    lines = ["#!/bin/bash",
             "# Written by tools/slurm_batch.py submit: gathers the per-video summaries into report.csv/.txt",
             f"#SBATCH --job-name={args.job_name}-gather",
             f"#SBATCH --output={p['logs']}/gather-%j.log",
             f"#SBATCH --chdir={cfg['out']}"]
    if args.partition:
        lines.append(f"#SBATCH --partition={args.partition}")
    if args.time:
        lines.append(f"#SBATCH --time={args.time}")
    lines.append(f"exec {shlex.quote(cfg['python'])} {shlex.quote(TOOL)} gather {shlex.quote(cfg['out'])}")
    return "\n".join(lines) + "\n"


def sbatch(cmd):
    say("$ " + shlex.join(cmd))
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"sbatch failed ({r.returncode}): {(r.stderr or r.stdout).strip()}")
    return r.stdout.strip().split(";")[0]  # --parsable: "id" or "id;cluster"


def wait_for(jobs, poll):
    while True:
        left = [j for j in jobs if subprocess.run(["squeue", "-h", "-j", j, "-o", "%i"], capture_output=True,
                                                  text=True).stdout.strip()]
        if not left:
            return
        time.sleep(poll)


def cmd_submit(args):
    out = os.path.abspath(args.out)
    p = paths(out)
    videos = find_videos(args.videos, args.list, args.recursive)
    if args.model and not os.path.isfile(args.model):
        raise Usage(f"no such model: {args.model}")
    for kv in args.set:
        if "=" not in kv:
            raise Usage(f"--set needs NAME=VALUE, got '{kv}'")
    if args.tasks is not None and args.tasks < 1:
        raise Usage("--tasks must be at least 1")
    blender = shutil.which(args.blender) or args.blender
    if not shutil.which(args.blender) and not os.path.isabs(args.blender):
        say(f"note: {args.blender} is not on this machine's PATH; the nodes must have it")
    if not args.dry_run and not shutil.which("sbatch"):
        raise Usage("sbatch not found: run this on a Slurm submit host (or use --dry-run)")
    cfg = {"out": out, "model": os.path.abspath(args.model) if args.model else "", "preset": args.preset,
           "set": args.set, "interpolation": args.interpolation, "render": args.render,
           "backend": "cuda" if args.gpu else args.backend, "gpus": args.gpu or 0, "force": args.force,
           "blender": blender, "headless": HEADLESS, "python": sys.executable,
           "native": os.environ.get("SASL_NATIVE_PATH", "")}
    for d in (p["slurm"], p["logs"], p["summaries"], p["tasks"]):
        os.makedirs(d, exist_ok=True)
    if not args.force and shutil.which("squeue"):
        busy = active_jobs(p)
        if busy:
            raise Usage(f"earlier jobs for {out} are still queued or running: {', '.join(busy)}; wait for them, "
                        "scancel them, or pass --force")
    todo, lines = [], []

    def note(msg):  # printed, and kept in logs/submit-<array job>.log
        say(msg)
        lines.append(msg)
    for v in videos:
        done, why = (False, "--force") if args.force else completeness(v, cfg)
        if done:
            note(f"skip {stem_of(v)}: {why}")
        else:
            todo.append(v)
    skipped = len(videos) - len(todo)
    write_atomic(p["videos"], "".join(v + "\n" for v in videos))
    if not todo:
        if not args.dry_run:
            write_atomic(p["config"], json.dumps({**cfg, "tasks": 0}, indent=1) + "\n")
        say(f"all {len(videos)} videos are complete: nothing to submit; gathering the report here")
        return cmd_gather(argparse.Namespace(dir=out, quiet=False))
    tasks = min(args.tasks or min(len(todo), 100), len(todo))
    cfg["tasks"] = tasks
    write_atomic(p["todo"], "".join(v + "\n" for v in todo))
    write_atomic(p["config"], json.dumps(cfg, indent=1) + "\n")
    write_atomic(p["job"], job_script(cfg, p, args), 0o755)
    write_atomic(p["gather"], gather_script(cfg, p, args), 0o755)
    extra = [a for arg in args.sbatch_arg for a in shlex.split(arg)]
    array = f"0-{tasks - 1}" + (f"%{args.max_parallel}" if args.max_parallel else "")
    array_cmd = ["sbatch", "--parsable", f"--array={array}", *extra, p["job"]]
    gather_cmd = ["sbatch", "--parsable", "--dependency=afterany:<array job id>", "--kill-on-invalid-dep=no", *extra,
                  p["gather"]]
    note(f"{len(todo)} of {len(videos)} videos to animate ({skipped} complete, skipped) in {tasks} "
         f"task{'s' if tasks > 1 else ''}; outputs in {out}")
    if args.dry_run:
        say("dry run: wrote " + ", ".join(p[k] for k in ("videos", "todo", "config", "job", "gather")))
        say("would run: " + shlex.join(array_cmd))
        say("then: " + shlex.join(gather_cmd))
        return 0
    array_id = sbatch(array_cmd)
    gather_cmd[2] = f"--dependency=afterany:{array_id}"
    try:
        gather_id = sbatch(gather_cmd)
    except RuntimeError as e:
        say(f"{e}\nthe array {array_id} runs; gather by hand when it ends: {shlex.join([sys.executable, TOOL, 'gather', out])}")
        gather_id = None
    jobs = read_json(p["jobs"], [])
    jobs.append({"submitted": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "array": array_id, "gather": gather_id,
                 "tasks": tasks, "todo": len(todo), "videos": len(videos), "skipped": skipped})
    write_atomic(p["jobs"], json.dumps(jobs, indent=1) + "\n")
    note(f"submitted array job {array_id} ({tasks} task{'s' if tasks > 1 else ''}, logs {p['logs']}/{array_id}_<task>.log)"
         + (f" and gather job {gather_id} (after it: {p['report_txt']})" if gather_id else ""))
    write_atomic(os.path.join(p["logs"], f"submit-{array_id}.log"), "\n".join(lines) + "\n")
    if not args.wait:
        return 0 if gather_id else 1
    say("waiting for the jobs to end ...")
    wait_for([j for j in (array_id, gather_id) if j], args.poll)
    if not gather_id or not os.path.exists(p["report_txt"]):
        return cmd_gather(argparse.Namespace(dir=out, quiet=False))
    with open(p["report_txt"]) as f:
        sys.stdout.write(f.read())
    rows = list(csv.DictReader(open(p["report_csv"])))
    return 0 if all(r["status"] == "ok" for r in rows) else 1


# ---------------------------------------------------------------------------------------------- task

def choose_backend(cfg):
    if cfg["backend"] in ("cpu", "cuda"):
        return cfg["backend"], ("asked for with --gpu" if cfg["gpus"] else f"asked for with --backend {cfg['backend']}")
    smi = shutil.which("nvidia-smi")
    if smi:
        try:
            r = subprocess.run([smi, "-L"], capture_output=True, text=True, timeout=60)
            gpus = [ln for ln in r.stdout.splitlines() if ln.startswith("GPU ")]
            if r.returncode == 0 and gpus:
                return "cuda", f"nvidia-smi -L lists {len(gpus)} GPU(s): {gpus[0]}"
        except (OSError, subprocess.TimeoutExpired):
            pass
    return "cpu", "no GPU listed by nvidia-smi -L on this node"


def describe_exit(rc):
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


class Stop(Exception):
    pass


def summary_id(path):
    try:
        st = os.stat(path)
        return st.st_ino, st.st_mtime_ns
    except OSError:
        return None


def cmd_task(args):
    out = os.path.abspath(args.dir)
    p = paths(out)
    cfg = read_json(p["config"])
    if cfg is None:
        raise Usage(f"{p['config']} not found or unreadable: run submit first")
    todo = read_list(p["todo"])
    index = args.index if args.index is not None else int(os.environ.get("SLURM_ARRAY_TASK_ID", "0"))
    count = cfg["tasks"]
    if not 0 <= index < count:
        raise Usage(f"task index {index} outside 0-{count - 1}")
    share = todo[index::count]
    job = os.environ.get("SLURM_ARRAY_JOB_ID") or os.environ.get("SLURM_JOB_ID") or f"local{os.getpid()}"
    node = os.environ.get("SLURMD_NODENAME") or socket.gethostname()
    log = os.path.join(p["logs"], f"{job}_{index}.log") if "SLURM_ARRAY_JOB_ID" in os.environ else None
    state_path = os.path.join(p["tasks"], f"{job}_{index}.json")
    state = {"job": job, "task": index, "tasks": count, "node": node, "log": log, "videos": share,
             "started": time.time(), "results": {}}
    write_atomic(state_path, json.dumps(state, indent=1) + "\n")
    say(f"task {index} of {count} (job {job}_{index}) on {node}: {len(share)} videos")
    run = []
    for v in share:
        done, why = (False, "") if cfg["force"] else completeness(v, cfg)
        if done:
            say(f"skip {stem_of(v)}: {why}")
            state["results"][stem_of(v)] = "skipped"
        else:
            run.append(v)
    backend, why = choose_backend(cfg) if run else ("-", "")
    if run:
        say(f"backend {backend}: {why}")
    env = dict(os.environ)
    if cfg["native"] and "SASL_NATIVE_PATH" not in env:
        env["SASL_NATIVE_PATH"] = cfg["native"]
    child = [None]
    stopping = []

    def on_term(signum, frame):  # scancel or the time limit: pass it on, record, stop
        stopping.append(signum)
        if child[0] is not None and child[0].poll() is None:
            child[0].send_signal(signal.SIGTERM)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    remaining = list(run)
    while remaining and not stopping:
        before = {v: summary_id(os.path.join(p["summaries"], stem_of(v) + ".json")) for v in remaining}
        cmd = [cfg["blender"], "-b", "--factory-startup", "--python-exit-code", "1", "-P", cfg["headless"], "--",
               "animate", *remaining, "--out", out, "--summary-dir", p["summaries"], "--backend", backend,
               "--interpolation", cfg["interpolation"]]
        if cfg["model"]:
            cmd += ["--model", cfg["model"]]
        if cfg["preset"]:
            cmd += ["--preset", cfg["preset"]]
        for kv in cfg["set"]:
            cmd += ["--set", kv]
        if cfg["render"]:
            cmd.append("--render")
        if cfg["gpus"] > 1 and backend == "cuda":
            cmd += ["--devices", "all"]
        say("$ " + shlex.join(cmd))
        try:
            child[0] = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT)
        except OSError as e:
            for v in remaining:
                fail(v, cfg, p, state, f"cannot start {cfg['blender']}: {e.strerror or e}")
            break
        why_stopped = ""  # headless's own last word when it stops before the videos (no module, bad option)
        for raw in child[0].stdout:  # into the task's log as it comes
            sys.stdout.buffer.write(raw)
            sys.stdout.buffer.flush()
            line = raw.decode(errors="replace").strip()
            if line.startswith("headless: ") and " videos animated" not in line:
                why_stopped = line
        rc = child[0].wait()
        finished, missing = [], []
        for v in remaining:
            path = os.path.join(p["summaries"], stem_of(v) + ".json")
            (finished if summary_id(path) not in (None, before[v]) else missing).append(v)
        for v in finished:
            annotate(v, p, state)
        remaining = []
        if not missing or stopping:
            break
        if rc in (0, 1):  # headless ended by itself without these: it could not start, or could not write them
            for v in missing:
                fail(v, cfg, p, state, f"no result from blender ({describe_exit(rc)})"
                     + (f": {why_stopped}" if why_stopped else "; see the log"))
        else:  # blender died on the video it was on (they go in order): that one fails, the rest go again
            fail(missing[0], cfg, p, state, f"blender {describe_exit(rc)} while on this video")
            remaining = missing[1:]
            if remaining:
                say(f"blender {describe_exit(rc)} on {stem_of(missing[0])}: going on with the {len(remaining)} left")
    state["finished"] = time.time()
    state["stopped"] = bool(stopping)
    failed = [s for s, r in state["results"].items() if r == "failed"]
    not_done = [stem_of(v) for v in share if stem_of(v) not in state["results"]]
    state["exit"] = 1 if failed or not_done else 0
    write_atomic(state_path, json.dumps(state, indent=1) + "\n")
    say(f"task {index}: {sum(r == 'ok' for r in state['results'].values())} animated, "
        f"{sum(r == 'skipped' for r in state['results'].values())} skipped (complete), {len(failed)} failed"
        + (f": {', '.join(failed)}" if failed else "")
        + (f"; stopped by {signal.Signals(stopping[0]).name} before {', '.join(not_done)}" if stopping and not_done else ""))
    return state["exit"]


def annotate(video, p, state, record=None):
    """Adds where the video ran (job, task, node, log) and the video's size and time to its summary."""
    path = os.path.join(p["summaries"], stem_of(video) + ".json")
    rec = record if record is not None else read_json(path, {})
    rec.update({"job": f"{state['job']}_{state['task']}", "node": state["node"], "log": state["log"],
                **video_stat(video)})
    write_atomic(path, json.dumps(rec, indent=1) + "\n")
    state["results"][stem_of(video)] = "ok" if rec.get("status") == "ok" else "failed"


def fail(video, cfg, p, state, error):
    say(f"{os.path.basename(video)}: FAILED: {error}")
    annotate(video, p, state, {"video": video, "stem": stem_of(video), "status": "failed", "error": error,
                               "model": cfg["model"], "preset": cfg["preset"], "set": cfg["set"],
                               "render": cfg["render"], "interpolation": cfg["interpolation"],
                               "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})


# ---------------------------------------------------------------------------------------------- gather

def latest_tasks(p):
    """Per video, the latest task state that had it in its share; and every task state."""
    states = []
    if os.path.isdir(p["tasks"]):
        for name in os.listdir(p["tasks"]):
            if name.endswith(".json") and not name.startswith("."):
                s = read_json(os.path.join(p["tasks"], name))
                if s:
                    states.append(s)
    states.sort(key=lambda s: s.get("started", 0))
    per_video = {}
    for s in states:
        for v in s.get("videos", []):
            per_video[v] = s
    return per_video, states


def rows_for(out):
    p = paths(out)
    cfg = read_json(p["config"])
    if cfg is None:
        raise Usage(f"{p['config']} not found or unreadable: nothing was submitted to {out}")
    videos = read_list(p["videos"])
    per_video, states = latest_tasks(p)
    jobs = read_json(p["jobs"], [])
    last = jobs[-1] if jobs else {}
    rows = []
    for v in videos:
        stem = stem_of(v)
        rec = read_json(os.path.join(p["summaries"], stem + ".json")) or {}
        task = per_video.get(v)
        done, why = completeness(v, cfg)
        if done:
            status, error, log = "ok", "", rec.get("log") or ""
        elif rec.get("status") == "failed" and rec.get("video") == v:
            status, error, log = "failed", rec.get("error") or "", (task or {}).get("log") or rec.get("log") or ""
        else:
            status, log = "not done", (task or {}).get("log") or ""
            if task is None:
                error = f"no task has run it yet ({why})"
                if last.get("array"):
                    error = f"its task of job {last['array']} never started (cancelled before it ran?) ({why})"
            elif "finished" not in task:
                error = f"its task {task['job']}_{task['task']} on {task['node']} did not finish (killed, timed out or node lost) ({why})"
            elif task.get("stopped"):
                error = f"its task {task['job']}_{task['task']} was stopped (scancel or time limit) before it ({why})"
            else:
                error = why
        ok = status == "ok"
        rows.append({"video": v, "stem": stem, "status": status,
                     "frames": rec.get("frames") if ok else "", "processed": rec.get("processed") if ok else "",
                     "faces": rec.get("faces") if ok else "", "fps": rec.get("fps") if ok else "",
                     "seconds": rec.get("seconds") if ok else "",
                     "node": (rec.get("node") or rec.get("host") or "") if status != "not done" else "",
                     "job": (rec.get("job") or "") if status != "not done" else "", "log": log, "error": error})
    return rows, states, last


def table(rows):
    heads = ["video", "status", "frames", "processed", "faces", "fps", "node", "job"]
    keys = ["stem"] + heads[1:]
    cells = [[(f"{r[k]:.1f}" if k == "fps" else str(r[k])) if r[k] not in (None, "") else "-" for k in keys]
             for r in rows]
    ok = [r for r in rows if r["status"] == "ok"]
    frames = sum(int(r["frames"]) for r in ok)
    seconds = sum(int(r["frames"]) / float(r["fps"]) for r in ok if r["fps"])
    cells.append(["total", f"{len(ok)}/{len(rows)} ok", str(frames), str(sum(int(r["processed"]) for r in ok)),
                  str(sum(int(r["faces"]) for r in ok)), f"{frames / seconds:.1f}" if seconds else "-", "", ""])
    cells = [[c if i or len(c) <= 40 else c[:37] + "..." for i, c in enumerate(row)] for row in cells]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    num = {2, 3, 4, 5}

    def line(cs):
        return "  ".join(c.rjust(w) if i in num else c.ljust(w) for i, (c, w) in enumerate(zip(cs, widths))).rstrip()
    return [line(heads), line(["-" * w for w in widths])] + [line(c) for c in cells[:-1]] + \
        [line(["-" * w for w in widths]), line(cells[-1])]


def cmd_gather(args):
    out = os.path.abspath(args.dir)
    p = paths(out)
    rows, states, last = rows_for(out)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_atomic(p["report_csv"], buf.getvalue())
    bad = [r for r in rows if r["status"] != "ok"]
    text = [f"SASL avatar batch on Slurm: {out}",
            f"{len(rows)} videos: {len(rows) - len(bad)} animated, {sum(r['status'] == 'failed' for r in rows)} failed, "
            f"{sum(r['status'] == 'not done' for r in rows)} not done"
            + (f" (last array job {last['array']}: {last.get('tasks')} tasks over {last.get('todo')} videos, "
               f"{last.get('skipped')} skipped as complete)" if last.get("array") else ""),
            "fps: frames per second of the analysis", ""]
    text += table(rows)
    if bad:
        text += ["", "Failed or not done:"]
        text += [f"  {r['stem']}: {r['status']}: {r['error']}" + (f"\n      log: {r['log']}" if r["log"] else "")
                 for r in bad]
    if last.get("array"):
        mine = [s for s in states if s.get("job") == last["array"]]
        seen = {s["task"] for s in mine}
        broken = [s for s in mine if s.get("exit") != 0]
        never = [i for i in range(last.get("tasks") or 0) if i not in seen]
        if broken or never:
            text += ["", f"Tasks of job {last['array']} that did not end well:"]
            for s in sorted(broken, key=lambda s: s["task"]):
                what = ("did not finish" if "finished" not in s else "was stopped" if s.get("stopped")
                        else f"exit {s.get('exit')}")
                text.append(f"  task {s['task']} on {s['node']}: {what}; log: {s.get('log')}")
            for i in never:
                log = os.path.join(p["logs"], "%s_%d.log" % (last["array"], i))
                text.append(f"  task {i}: never started (cancelled while pending?); its log would be {log}")
    text += ["", f"report.csv: {p['report_csv']}"]
    write_atomic(p["report_txt"], "\n".join(text) + "\n")
    if not getattr(args, "quiet", False):
        say("\n".join(text))
    return 1 if bad else 0


def cmd_status(args):
    out = os.path.abspath(args.dir)
    rows, _, _ = rows_for(out)
    for r in rows:
        say(f"{r['stem']}: {r['status']}" + (f": {r['error']}" if r["error"] else ""))
    return 0


# ---------------------------------------------------------------------------------------------- main

def parse(argv):
    ap = argparse.ArgumentParser(prog="slurm_batch.py", description="Run the headless SASL avatar batch as a Slurm job array")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("submit", help="write the job script and submit the array and its gather job")
    s.add_argument("videos", nargs="*", help="videos, or folders of videos")
    s.add_argument("--list", action="append", default=[], metavar="FILE", help="a file with one video path a line")
    s.add_argument("--recursive", action="store_true", help="look for videos in subfolders of the folders too")
    s.add_argument("--out", required=True, help="output folder (DIR/<stem>.blend, .csv, .mp4; DIR/slurm; DIR/report.*)")
    s.add_argument("--tasks", type=int, help="array tasks (default: one per video to do, at most 100)")
    s.add_argument("--gpu", type=int, nargs="?", const=1, default=0, metavar="N",
                   help="ask for N GPUs a task (--gres=gpu:N, default 1) and use CUDA")
    s.add_argument("--backend", choices=["auto", "cpu", "cuda"], default="auto",
                   help="auto (default): CUDA on nodes where nvidia-smi -L lists a GPU, CPU elsewhere")
    s.add_argument("--partition")
    s.add_argument("--time", help="time limit of a task (sbatch --time)")
    s.add_argument("--mem", help="memory a task (sbatch --mem)")
    s.add_argument("--cpus-per-task", type=int)
    s.add_argument("--max-parallel", type=int, help="tasks running at once (--array=...%%K)")
    s.add_argument("--job-name", default="sasl-avatar")
    s.add_argument("--sbatch-arg", action="append", default=[], metavar="ARG",
                   help="more sbatch options for both jobs, e.g. --sbatch-arg=--account=proj")
    s.add_argument("--render", action="store_true", help="also write the side-by-side MP4s")
    s.add_argument("--model", default="", help="model (default: the bundled default model)")
    s.add_argument("--preset", default="")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    s.add_argument("--interpolation", default="BEZIER", choices=["BEZIER", "LINEAR", "CONSTANT"])
    s.add_argument("--blender", default="blender", help="Blender on the nodes (default: blender on PATH)")
    s.add_argument("--force", action="store_true", help="redo complete videos too")
    s.add_argument("--dry-run", action="store_true", help="write the scripts and print the sbatch commands only")
    s.add_argument("--wait", action="store_true", help="wait for the jobs and print the report")
    s.add_argument("--poll", type=float, default=5.0, help="with --wait: seconds between squeue polls")
    t = sub.add_parser("task", help="run one array task's share (what job.sh runs)")
    t.add_argument("dir")
    t.add_argument("--index", type=int, help="task index (default: $SLURM_ARRAY_TASK_ID)")
    g = sub.add_parser("gather", help="write DIR/report.csv and DIR/report.txt")
    g.add_argument("dir")
    g.add_argument("--quiet", action="store_true")
    st = sub.add_parser("status", help="per video: ok, failed or not done")
    st.add_argument("dir")
    return ap.parse_args(argv)


def main(argv):
    args = parse(argv)
    try:
        return {"submit": cmd_submit, "task": cmd_task, "gather": cmd_gather, "status": cmd_status}[args.command](args)
    except Usage as e:
        print(f"slurm_batch: {e}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError) as e:
        print(f"slurm_batch: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
