"""tools/validate_by_subject.py: C, gamma and mirroring chosen on training subjects held out."""
import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import BUILD, SASL, make_clip

TOOL = os.path.join(os.path.dirname(__file__), "..", "..", "tools", "validate_by_subject.py")


def run_tool(*args):
    env = dict(os.environ, SASL_BUILD_DIR=str(BUILD), SASL_BIN=str(SASL))
    return subprocess.run([sys.executable, TOOL, *map(str, args)], capture_output=True, text=True, env=env, timeout=600)


def make_corpus(tmp_path):
    """Two training subjects (two clips and one), and a held-out one whose labels are unreadable:
    the tool must never read the test split."""
    d = tmp_path / "clips"
    d.mkdir()
    a, b = make_clip(d, "a", seed=31, frames=150), make_clip(d, "b", seed=32, frames=60)
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    rows = []
    for stem, (video, labels), subject, split in (("s01_Bye_1", a, "s01", "train"), ("s01_Eat_1", b, "s01", "train"),
                                                  ("s03_Wide_1", b, "s03", "train"), ("s02_Why_1", b, "s02", "test")):
        shutil.copy(video, corpus / f"{stem}.mp4")
        shutil.copy(labels, corpus / f"{stem}.csv")
        (corpus / f"{stem}.json").write_text(json.dumps({"subject": subject, "split": split, "sign": stem.split("_")[1]}))
        rows.append(f"{stem}.mp4,{stem}.csv,{stem}.json,{subject},{split},{stem.split('_')[1]},1,15,640,480,0,0")
    (corpus / "s02_Why_1.csv").write_text("not,a,label,file\n")
    (corpus / "index.csv").write_text("video,labels,meta,subject,split,sign,seed,fps,width,height,frames,seconds\n" +
                                      "\n".join(rows) + "\n")
    return corpus


@pytest.mark.slow
def test_settings_are_trained_on_the_rest_and_scored_on_the_held_out_training_subject(tmp_path):
    corpus = make_corpus(tmp_path)
    r = run_tool(corpus, "--validate", "s03", "--C", "4,64", "--log2g", "-9", "--mirror", "both",
                 "--features", tmp_path / "features", "--jobs", "2")
    assert r.returncode == 0, r.stderr
    assert "training on 2 videos of s01 (every frame); validating on 1 videos of s03; 4 settings" in r.stderr
    rows = [line for line in r.stdout.splitlines() if line.startswith("| o")]
    assert len(rows) == 4, r.stdout
    assert sum("**best**" in line for line in rows) == 1
    for line in rows:
        cells = [c.strip().replace(" **best**", "") for c in line.strip("|").split("|")]
        exact, within = float(cells[3]), float(cells[4])
        assert 0 <= exact <= within <= 100
    # Every 2nd frame of the seed-1 videos: fewer frames, the same validation videos.
    r = run_tool(corpus, "--validate", "s03", "--C", "4", "--mirror", "off", "--every", "2", "--train-seeds", "1",
                 "--validate-seeds", "1", "--features", tmp_path / "features", "--jobs", "2")
    assert r.returncode == 0 and "(every 2nd frame)" in r.stderr, r.stderr
    # The features of the training subjects' videos were extracted once, and only theirs.
    assert sorted(os.listdir(tmp_path / "features" / "default")) == ["s01_Bye_1.saslfeat", "s01_Eat_1.saslfeat"]


def test_bad_requests_give_one_line_and_exit_code_1(tmp_path):
    corpus = make_corpus(tmp_path)
    for args, match in (((corpus, "--validate", "s02"), "must name training subjects"),
                        ((corpus, "--validate", "s01,s03"), "nothing left to train on"),
                        ((corpus, "--validate", "s03", "--C", "x"), "not a comma-separated list"),
                        ((corpus, "--validate", "s03", "--train-seeds", "2"), "--train-seeds 2: no such videos"),
                        ((corpus, "--validate", "s03", "--every", "0"), "--every must be 1 or more"),
                        ((tmp_path / "nowhere", "--validate", "s03"), "not found")):
        # Features into the test's own folder: the default (the source tree's out/features) is the real
        # corpus's cache, which these clips' names (s01_Bye_1, ...) would overwrite.
        r = run_tool(*args, "--features", tmp_path / "features")
        assert r.returncode == 1, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("validate_by_subject: error:") and match in lines[0], r.stderr
    # Every refusal comes before any extraction.
    assert not (tmp_path / "features" / "default").exists() or not os.listdir(tmp_path / "features" / "default")


@pytest.mark.slow
def test_features_older_than_their_video_are_extracted_again(tmp_path):
    corpus = make_corpus(tmp_path)
    features = tmp_path / "features"
    stale = features / "default" / "s01_Eat_1.saslfeat"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"SASLFEAT 1\nnot what the video gives\n")
    os.utime(stale, (1, 1))  # older than the video
    r = run_tool(corpus, "--validate", "s03", "--C", "4", "--mirror", "off", "--features", features, "--jobs", "2")
    assert r.returncode == 0, r.stderr
    assert stale.stat().st_mtime > 1 and b"not what the video gives" not in stale.read_bytes()
