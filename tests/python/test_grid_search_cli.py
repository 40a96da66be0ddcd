"""`sasl grid-search`: the precomputed-kernel and the plain RBF path give every (C, gamma) the same
rate and choose alike, svm-train -v (Debian libsvm-tools, when installed) reports the chosen pair's
rate, and bad input is refused."""
import os
import random
import re
import subprocess

from conftest import run_sasl

SVM_TRAIN = "/usr/bin/svm-train"


def write_data(path, seed=3):
    """48 rows, 4 classes: a few class-typical features over random ones, values k/255."""
    rnd = random.Random(seed)
    lines = []
    for i in range(48):
        c = i % 4
        feats = {}
        for _ in range(6):
            feats[1 + c * 10 + rnd.randrange(8)] = rnd.randrange(128, 256) / 255
        for _ in range(4):
            feats[1 + rnd.randrange(60)] = rnd.randrange(1, 256) / 255
        lines.append(f"{4 - c} " + " ".join(f"{k}:{v!r}" for k, v in sorted(feats.items())))
    path.write_text("\n".join(lines) + "\n")


def best(stdout):
    return re.search(r"best: log2c=(\S+) log2g=(\S+) C=\S+ gamma=\S+ rate=(\S+)%", stdout).groups()


def job_rates(stderr):
    return [line.split("] ", 1)[1].split(" (best")[0] for line in stderr.splitlines() if "] log2c=" in line]


def test_both_paths_agree_and_svm_train_reports_the_same_rate(sasl_bin, tmp_path):
    data = tmp_path / "d.txt"
    write_data(data)
    args = ("grid-search", "--libsvm", data, "--log2c", "-1,7,4", "--log2g", "-7,1,4", "--folds", "3", "--threads", "2")
    pre = run_sasl(*args)
    rbf = run_sasl(*args, "--kernel", "rbf")
    assert "precomputed kernel" in pre.stdout and "plain RBF kernel" in rbf.stdout
    assert best(pre.stdout) == best(rbf.stdout)
    assert job_rates(pre.stderr) == job_rates(rbf.stderr)
    assert len(job_rates(pre.stderr)) == 9
    assert len(set(r.split("rate=")[1] for r in job_rates(pre.stderr))) > 1, "every pair alike: the test shows nothing"
    if os.path.exists(SVM_TRAIN):
        log2c, log2g, rate = best(pre.stdout)
        out = subprocess.run([SVM_TRAIN, "-q", "-v", "3", "-c", repr(2 ** float(log2c)), "-g", repr(2 ** float(log2g)),
                              "-m", "200", str(data)], capture_output=True, text=True, timeout=120).stdout
        assert f"Cross Validation Accuracy = {rate}%" in out, out


def test_bad_input_refused(sasl_bin, tmp_path):
    r = run_sasl("grid-search", check=False)
    assert r.returncode == 2 and "--libsvm FILE or --data" in r.stderr
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2:0.5 1:0.25\n")
    r = run_sasl("grid-search", "--libsvm", bad, check=False)
    assert r.returncode == 1 and "line 1" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_sasl("grid-search", "--libsvm", bad, "--kernel", "gpu", check=False)
    assert r.returncode == 2
