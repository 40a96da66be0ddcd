"""Cluster batches on Slurm: tools/slurm_batch.py on a real one-machine Slurm cluster.

The cluster: munged, slurmctld and two slurmd (nodes n1 and n2, one CPU each, on 127.0.0.1 with ports of
their own), all started here in a temporary folder from Debian's slurm-wlm and munge (installed with apt-get
when missing), with no cgroups (proctrack/linuxproc, task/none), and shut down at the end whatever
happens. It needs root (the daemons run as root, as SlurmUser, and apt-get installs them); as another user
the cluster test is skipped with that reason. The task's crash handling and the job script are tested
without Slurm, as any user.
"""
import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest

from conftest import ROOT, real_clip
from test_blender import SCRIPTS, module_env, run_blender

pytestmark = pytest.mark.slurm

TOOL = ROOT / "tools" / "slurm_batch.py"
CLIPS = ["asl_soup_320x240.mp4", "asl_football_640x360.mp4", "sgbfss_signer_640x480.mp4"]
PROGRAMS = ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol", "scancel", "sinfo"]
NODES = ["n1", "n2"]


def tool(*args, env=None, timeout=120, check=True):
    r = subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True, text=True, env=env,
                       timeout=timeout)
    print(f"$ slurm_batch.py {' '.join(map(str, args))}  (exit {r.returncode})\n{r.stdout}{r.stderr}")
    if check:
        assert r.returncode == 0, r.stdout + r.stderr
    return r


# ---------------------------------------------------------------------------------------------- without Slurm

FAKE_BLENDER = r'''#!/usr/bin/env python3
# Stands in for blender -b ... headless.py -- animate V... --out D --summary-dir S: writes each video's
# outputs and summary, and dies of SIGSEGV on a video whose name has "crash" in it.
import json, os, signal, sys
a = sys.argv[sys.argv.index("animate") + 1:]
videos = a[:a.index("--out")]
out, sums = a[a.index("--out") + 1], a[a.index("--summary-dir") + 1]
print("fake blender:", " ".join(os.path.basename(v) for v in videos), flush=True)
for v in videos:
    stem = os.path.splitext(os.path.basename(v))[0]
    if "crash" in stem:
        os.kill(os.getpid(), signal.SIGSEGV)
    outputs = {k: os.path.join(out, stem + "." + k) for k in ("csv", "blend")}
    for path in outputs.values():
        open(path, "w").write("x\n")
    json.dump({"video": v, "stem": stem, "status": "ok", "error": None, "frames": 10, "processed": 8, "faces": 10,
               "fps": 50.0, "seconds": 0.2, "outputs": outputs, "model": "", "preset": "", "set": [], "render": False,
               "interpolation": "BEZIER", "finished": "now"}, open(os.path.join(sums, stem + ".json"), "w"))
'''


def test_task_goes_on_past_a_blender_crash_and_skips_complete_videos(tmp_path):
    fake = tmp_path / "fake_blender"
    fake.write_text(FAKE_BLENDER)
    fake.chmod(0o755)
    videos = []
    for name in ("a.mp4", "crash.mp4", "c.mp4"):
        (tmp_path / name).write_bytes(b"not read by the fake\n")
        videos.append(tmp_path / name)
    out = tmp_path / "out"
    r = tool("submit", *videos, "--out", out, "--tasks", "1", "--blender", fake, "--backend", "cpu", "--dry-run")
    assert "3 of 3 videos to animate" in r.stdout and "--array=0-0" in r.stdout
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM")}
    r = tool("task", out, "--index", "0", env=env, check=False)
    assert r.returncode == 1
    assert "crash.mp4: FAILED: blender killed by SIGSEGV while on this video" in r.stdout
    assert "going on with the 1 left" in r.stdout and "fake blender: c.mp4" in r.stdout
    assert "task 0: 2 animated, 0 skipped (complete), 1 failed: crash" in r.stdout
    r = tool("gather", out, check=False)
    assert r.returncode == 1
    rows = {row["stem"]: row for row in csv.DictReader(open(out / "report.csv"))}
    assert [rows[s]["status"] for s in ("a", "crash", "c")] == ["ok", "failed", "ok"]
    assert "killed by SIGSEGV" in rows["crash"]["error"]
    # run again: the two complete videos are skipped by the task itself, the crashing one is tried again
    r = tool("task", out, "--index", "0", env=env, check=False)
    assert "skip a: complete" in r.stdout and "skip c: complete" in r.stdout
    assert "fake blender: crash.mp4\n" in r.stdout
    # a changed setting makes a complete video due again
    r = tool("submit", *videos, "--out", out, "--tasks", "1", "--blender", fake, "--backend", "cpu",
             "--set", "skin_threshold=30", "--dry-run")
    assert "3 of 3 videos to animate (0 complete" in r.stdout
    r = tool("submit", *videos, "--out", out, "--tasks", "1", "--blender", fake, "--backend", "cpu", "--render", "--dry-run")
    assert "3 of 3 videos to animate (0 complete" in r.stdout, "not rendered yet"


def test_submit_writes_the_job_script_with_gpu_partition_and_options(tmp_path):
    v = real_clip(CLIPS[0])
    in_folder = sorted(p.name for p in v.parent.glob("*.mp4"))   # the folder may hold more clips than CLIPS
    out = tmp_path / "out"
    r = tool("submit", v.parent, "--out", out, "--gpu", "--partition", "gpu", "--time", "30", "--render",
             "--max-parallel", "2", "--sbatch-arg=--account=sasl", "--dry-run")
    job = (out / "slurm" / "job.sh").read_text()
    assert "#SBATCH --gres=gpu:1" in job and "#SBATCH --partition=gpu" in job and "#SBATCH --time=30" in job
    assert f"#SBATCH --output={out}/slurm/logs/%A_%a.log" in job and "slurm_batch.py task" in job
    cfg = json.loads((out / "slurm" / "config.json").read_text())
    assert cfg["backend"] == "cuda" and cfg["render"] and cfg["tasks"] == len(in_folder)
    assert f"--array=0-{len(in_folder) - 1}%2 --account=sasl" in r.stdout
    assert "--dependency=afterany:" in r.stdout and "gather.sh" in r.stdout
    assert (out / "slurm" / "videos.txt").read_text().splitlines() == [str(v.parent / c) for c in in_folder]
    twin = tmp_path / "twin"
    twin.mkdir()
    shutil.copy(v, twin / v.name)
    r = tool("submit", v, twin / v.name, "--out", tmp_path / "o2", "--dry-run", check=False)
    assert r.returncode == 2 and "would both write" in r.stderr


# ---------------------------------------------------------------------------------------------- the cluster

def ensure_slurm():
    if all(shutil.which(p) for p in PROGRAMS):
        return
    if os.geteuid() != 0:
        pytest.skip("the one-machine Slurm cluster needs root (its daemons run as root, and slurm-wlm and munge "
                    "install with apt-get): run the suite as root, or `apt-get install slurm-wlm munge` first "
                    "and run as root")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    cmd = ["apt-get", "install", "-y", "--no-install-recommends", "slurm-wlm", "munge"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    if r.returncode != 0:
        subprocess.run(["apt-get", "update"], capture_output=True, env=env, timeout=900)
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    if r.returncode != 0 or not all(shutil.which(p) for p in PROGRAMS):
        pytest.skip("could not install slurm-wlm and munge with apt-get: " + (r.stderr or r.stdout)[-500:])


def free_ports(n):
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def pid_of(path):
    try:
        return int(open(path).read().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def alive(pid):
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False


class Cluster:
    def __init__(self, d):
        self.d = d
        self.conf = d / "slurm.conf"
        self.socket = d / "munge-run" / "munge.socket.2"
        self.env = module_env(SLURM_CONF=str(self.conf))
        self.pidfiles = [d / "slurmctld.pid", *(d / f"slurmd-{n}.pid" for n in NODES)]

    def run(self, *cmd, check=True, timeout=60):
        r = subprocess.run(list(map(str, cmd)), capture_output=True, text=True, env=self.env, timeout=timeout)
        if check and r.returncode != 0:
            raise AssertionError(f"{' '.join(map(str, cmd))} failed ({r.returncode}): {r.stdout}{r.stderr}\n"
                                 + self.logs())
        return r

    def logs(self):
        text = []
        for log in sorted((self.d / "log").glob("*.log")) + [self.d / "munge" / "munged.log"]:
            if log.exists():
                text.append(f"--- {log.name} (last lines)\n" + "\n".join(log.read_text().splitlines()[-15:]))
        return "\n".join(text)

    def start(self):
        d = self.d
        for sub in ("munge", "munge-run", "state", "log", *(f"spool/{n}" for n in NODES)):
            (d / sub).mkdir(parents=True, exist_ok=True)
        os.chmod(d / "munge", 0o700)
        os.chmod(d / "munge-run", 0o755)
        key = d / "munge" / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o400)
        ctld_port, *node_ports = free_ports(1 + len(NODES))
        host = socket.gethostname().split(".")[0]
        nodes = "\n".join(f"NodeName={n} NodeHostname={host} NodeAddr=127.0.0.1 Port={p} CPUs=1 RealMemory=1000 "
                          "State=UNKNOWN" for n, p in zip(NODES, node_ports))
        self.conf.write_text(f"""\
ClusterName=sasltest
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={self.socket}
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool/%n
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd-%n.pid
SlurmctldLogFile={d}/log/slurmctld.log
SlurmdLogFile={d}/log/slurmd-%n.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
MailProg=/bin/true
SlurmdTimeout=60
InactiveLimit=0
KillWait=5
{nodes}
PartitionName=batch Nodes={','.join(NODES)} Default=YES MaxTime=30 State=UP
""")
        self.run("munged", "--force", f"--key-file={key}", f"--socket={self.socket}",
                 f"--pid-file={d}/munge/munged.pid", f"--log-file={d}/munge/munged.log",
                 f"--seed-file={d}/munge/munged.seed")
        self.run("slurmctld", "-f", self.conf, "-i")
        for n in NODES:
            self.run("slurmd", "-f", self.conf, "-N", n)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            r = self.run("sinfo", "-h", "-N", "-o", "%N %t", check=False)
            states = dict(ln.split() for ln in r.stdout.splitlines() if len(ln.split()) == 2)
            if r.returncode == 0 and all(states.get(n) == "idle" for n in NODES):
                print("cluster up: " + ", ".join(f"{n} {s}" for n, s in states.items()))
                return
            time.sleep(1)
        raise AssertionError("the nodes did not come up idle:\n" + r.stdout + r.stderr + "\n" + self.logs())

    def jobs(self):
        r = self.run("squeue", "-h", "-o", "%i %T %R", check=False)
        return [ln for ln in r.stdout.splitlines() if ln.strip()]

    def wait_idle(self, timeout):
        deadline = time.monotonic() + timeout
        while self.jobs():
            if time.monotonic() > deadline:
                raise AssertionError(f"jobs still queued after {timeout} s: {self.jobs()}\n" + self.logs())
            time.sleep(2)

    def stop(self):
        """Cancels whatever is left, stops slurmctld and the slurmds, then munged; whatever does not
        stop by itself is ended by the pid it wrote."""
        if self.conf.exists():
            try:
                if self.jobs():
                    self.run("scancel", "--full", *[ln.split()[0] for ln in self.jobs()], check=False)
                    deadline = time.monotonic() + 30
                    while self.jobs() and time.monotonic() < deadline:
                        time.sleep(1)
                self.run("scontrol", "shutdown", check=False)
            except (OSError, subprocess.TimeoutExpired):
                pass
        pids = [p for p in map(pid_of, self.pidfiles) if p]
        deadline = time.monotonic() + 20
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.5)
        for p in pids:
            if alive(p):
                os.kill(p, signal.SIGKILL)
        munged = pid_of(self.d / "munge" / "munged.pid")
        subprocess.run(["munged", f"--socket={self.socket}", "--stop"], capture_output=True, timeout=30)
        if munged and alive(munged):
            os.kill(munged, signal.SIGTERM)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    ensure_slurm()
    c = Cluster(tmp_path_factory.mktemp("slurm"))
    try:
        c.start()
        yield c
    finally:
        c.stop()


def read_report(out):
    return {row["stem"]: row for row in csv.DictReader(open(out / "report.csv"))}, (out / "report.txt").read_text()


@pytest.mark.blender
@pytest.mark.root
@pytest.mark.slow
def test_array_on_a_two_node_cluster_reports_failures_and_resumes(cluster, tmp_path):
    soup, football, signer = (real_clip(c) for c in CLIPS)
    broken = tmp_path / "videos" / "broken.mp4"
    broken.parent.mkdir()
    broken.write_text("this is a text file, not a video\n")
    out = tmp_path / "out"
    videos = [soup, broken, football, signer]  # task i of 3 gets videos i and i+3: [soup, signer], [broken], [football]
    submit = ["submit", *videos, "--out", out, "--tasks", "3", "--time", "10"]
    started = time.monotonic()

    # 1. The array, held while task 2 is cancelled: soup and signer animate, broken fails, football is not done.
    r = tool(*submit, "--sbatch-arg=--hold", env=cluster.env)
    first = json.loads((out / "slurm" / "jobs.json").read_text())[-1]
    assert first["tasks"] == 3 and first["todo"] == 4 and first["skipped"] == 0
    assert f"submitted array job {first['array']} (3 tasks" in r.stdout and f"gather job {first['gather']}" in r.stdout
    cluster.run("scancel", f"{first['array']}_2")
    cluster.run("scontrol", "release", first["array"])
    cluster.run("scontrol", "release", first["gather"])
    cluster.wait_idle(180)
    print(f"first array and gather done after {time.monotonic() - started:.0f} s")
    rows, text = read_report(out)
    print("== report.txt after the first array\n" + text)
    assert [rows[v.stem]["status"] for v in videos] == ["ok", "failed", "not done", "ok"]
    for v in (soup, signer):
        blend, csv_path = out / f"{v.stem}.blend", out / f"{v.stem}.csv"
        assert blend.is_file() and csv_path.is_file(), v
        frames = list(csv.DictReader(open(csv_path)))
        assert int(rows[v.stem]["frames"]) == len(frames) > 0
        assert int(rows[v.stem]["processed"]) == sum(f["processed"] in ("1", "true", "True") for f in frames) > 0
        assert int(rows[v.stem]["faces"]) > 0 and float(rows[v.stem]["fps"]) > 0
        assert rows[v.stem]["job"] == f"{first['array']}_0" and rows[v.stem]["node"] in NODES
    bad = rows["broken"]
    assert "not a video" in bad["error"] and bad["log"] == str(out / "slurm" / "logs" / f"{first['array']}_1.log")
    assert "broken.mp4: FAILED" in open(bad["log"]).read()
    assert "never started" in rows[football.stem]["error"]
    assert "2 animated, 1 failed, 1 not done" in text and f"log: {bad['log']}" in text
    assert "task 1 on n" in text and "exit 1" in text and "task 2: never started" in text
    assert (out / "slurm" / "logs" / f"gather-{first['gather']}.log").exists()
    states = [json.loads(p.read_text()) for p in (out / "slurm" / "tasks").glob("*.json")]
    assert {s["node"] for s in states} == set(NODES), "the two running tasks ran on the two nodes"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{v.stem}.{e}" for v in (soup, signer) for e in ("blend", "csv")] + ["report.csv", "report.txt", "slurm"])
    check = run_blender(SCRIPTS / "check_blend_keys.py", out / f"{soup.stem}.csv", blend=out / f"{soup.stem}.blend")
    n = int(rows[soup.stem]["processed"])
    assert f"KEYS {n} {n} PROCESSED {n}" in check
    kept = {v.stem: (out / f"{v.stem}.blend").stat().st_mtime_ns for v in (soup, signer)}

    # 2. The same command again: the complete videos are skipped, football is animated, broken fails again.
    r = tool(*submit, env=cluster.env)
    second = json.loads((out / "slurm" / "jobs.json").read_text())[-1]
    for v in (soup, signer):
        assert f"skip {v.stem}: complete" in r.stdout
    assert "2 of 4 videos to animate (2 complete, skipped) in 2 tasks" in r.stdout
    submit_log = (out / "slurm" / "logs" / f"submit-{second['array']}.log").read_text()
    assert f"skip {soup.stem}: complete" in submit_log
    cluster.wait_idle(180)
    print(f"resumed array and gather done after {time.monotonic() - started:.0f} s")
    rows, text = read_report(out)
    print("== report.txt after the resumed array\n" + text)
    assert [rows[v.stem]["status"] for v in videos] == ["ok", "failed", "ok", "ok"]
    assert rows[football.stem]["job"].startswith(f"{second['array']}_")
    assert rows[soup.stem]["job"] == f"{first['array']}_0"  # made by the first array, not redone
    assert {v.stem: (out / f"{v.stem}.blend").stat().st_mtime_ns for v in (soup, signer)} == kept
    assert rows["broken"]["log"].startswith(str(out / "slurm" / "logs" / f"{second['array']}_"))
    assert "3 animated, 1 failed, 0 not done" in text and "2 skipped as complete" in text
    assert (out / f"{football.stem}.blend").is_file() and (out / f"{football.stem}.csv").is_file()
    football_log = rows[football.stem]["log"]
    assert f"{football.stem}: " in open(football_log).read() and "\nskip " not in open(football_log).read()

    # 3. A task started again after its videos completed skips them itself (its log says so).
    todo = (out / "slurm" / "todo.txt").read_text().splitlines()
    index = todo.index(str(football))
    env = {k: v for k, v in cluster.env.items() if not k.startswith("SLURM_")}
    r = tool("task", out, "--index", index, env=env)
    assert f"skip {football.stem}: complete" in r.stdout and "0 animated, 1 skipped" in r.stdout
    print(f"cluster test body: {time.monotonic() - started:.0f} s")
