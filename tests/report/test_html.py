"""The static HTML report of tiny real runs, checked on disk and in headless Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.report.data import ReportError, find_runs
from autorobotist.report.html import OFFLINE_BANNER, write_report
from autorobotist.run.runner import RunConfig, RunContext, start_run
from autorobotist.skills.library import SkillLibrary
from autorobotist.store import RunStore

CHROMIUM = Path("/usr/bin/chromium")
needs_chromium = pytest.mark.skipif(not CHROMIUM.exists(), reason="headless Chromium (/usr/bin/chromium) is missing; "
                                    "install the Debian package `chromium` (scripts/setup.sh does)")
EVIL = ["<script>alert(1)</script>", "<img src=x onerror=alert(1)>"]


def make_run(path: Path, method: str, budget: int = 75, seed: int = 0) -> Path:
    proto = make_protocol("debug")
    options = {"llm": "offline"} if method == "auto" else {}
    cfg = RunConfig("Walker-v0", 5, method, budget, proto.name, proto.params(), seed, options=options)
    start_run(cfg, path, executor=InlineExecutor(), progress=False, ctx=RunContext())
    return path


@pytest.fixture(scope="module")
def exp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An experiment folder: auto and ga runs (seed 0) plus an auto run of seed 1, nested one level."""
    root = tmp_path_factory.mktemp("exp")
    make_run(root / "walker" / "auto-s0", "auto")
    make_run(root / "walker" / "ga-s0", "ga")
    make_run(root / "walker" / "auto-s1", "auto", seed=1)
    make_run(root / "walker" / "ga-s1", "ga", seed=1)
    return root


@pytest.fixture(scope="module")
def evil_run(tmp_path_factory: pytest.TempPathFactory, exp: Path) -> Path:
    """A copy of an auto run whose LLM record and library rule text carry markup, with a merge in its audit."""
    run = tmp_path_factory.mktemp("evil") / "auto-evil"
    shutil.copytree(exp / "walker" / "auto-s0", run)
    with RunStore.open(run) as store:
        store.write_llm_record({"seq": 999, "operation": "propose", "prompt": f"design {EVIL[0]} now",
                                "text": f"answer {EVIL[1]} done", "tokens_in": 5, "tokens_out": 7, "latency_s": 0.1,
                                "error": None, "model": "m"}, generation=1)
    lib = SkillLibrary.load(run / "library.json")
    skill = next(s for s in lib.skills.values() if s.leaves)
    skill.leaves[0].description = f"rule text {EVIL[1]} here"
    other = lib.add_skill("twin_arch", ["Walker-v0"], skill.l1.structure,
                          "an arch with two separated feet and horizontal actuators across the top span of the body",
                          gen=2)
    lib.merge([skill.skill_id, other.skill_id], "arch_family", f"same arch {EVIL[0]}", gen=2)
    lib.save(run / "library.json")
    return run


def _srcs(index: Path) -> list[str]:
    return re.findall(r'<img[^>]*\ssrc="([^"]+)"', index.read_text())


def _chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp / 'profile'}"]
    return subprocess.run([str(CHROMIUM), *flags, *args], capture_output=True, text=True, timeout=90)


def test_find_runs(exp: Path, tmp_path: Path) -> None:
    runs = find_runs(exp)
    assert [p.name for p in runs] == ["auto-s0", "auto-s1", "ga-s0", "ga-s1"]
    assert find_runs(exp / "walker" / "ga-s0") == [exp / "walker" / "ga-s0"]
    with pytest.raises(ReportError, match="no runs"):
        find_runs(tmp_path)
    with pytest.raises(ReportError):
        find_runs(tmp_path / "missing")


def test_runs_with_the_same_folder_name_get_distinct_labels(exp: Path, tmp_path: Path) -> None:
    for seed in ("s0", "s1"):
        shutil.copytree(exp / "walker" / f"ga-{seed}", tmp_path / "many" / seed / "ga")
    text = write_report([tmp_path / "many"], tmp_path / "rep").read_text()
    assert '<span class="run">s0/ga</span>' in text and '<span class="run">s1/ga</span>' in text


def test_report_of_experiment_folder(exp: Path, tmp_path: Path) -> None:
    index = write_report([exp], tmp_path / "rep")
    assert index == tmp_path / "rep" / "index.html"
    text = index.read_text()
    srcs = _srcs(index)
    assert len(srcs) > 20
    for src in srcs:
        assert not re.match(r"[a-z]+:", src), src  # local, relative images only
        assert (index.parent / src).is_file(), src
    assert not re.search(r'(src|href)="(https?:)?//', text)  # nothing remote
    assert "<link" not in text and "@import" not in text
    # header, banner, sections
    assert OFFLINE_BANNER in text and "auto-s0" in text and "auto-s1" in text
    for sid in ("runs", "curves", "compare", "generations", "elites", "trace", "library", "llm"):
        assert f'id="{sid}"' in text, sid
    assert "mean [95% CI] over 2 seeds" in text  # two auto seeds vs their GA seeds
    lib = SkillLibrary.load(exp / "walker" / "auto-s0" / "library.json")
    assert lib.skills
    for sid in lib.skills:
        assert f'data-skill="{sid}"' in text
    with RunStore.open(exp / "walker" / "auto-s0") as store:
        n_llm = len(store.llm_records())
        gens = store.generations()
    assert f"all {n_llm} requests" in text
    assert all(f"<td class=\"num\">{g['generation']}</td>" in text for g in gens)


def test_baseline_rewrite_and_two_runs(exp: Path, tmp_path: Path) -> None:
    auto, ga = exp / "walker" / "auto-s0", exp / "walker" / "ga-s1"
    out = tmp_path / "rep"
    index = write_report([auto], out, baseline=ga)  # the baseline is added to the runs
    text = index.read_text()
    assert "ga-s1" in text and "baseline" in text and "mean [95% CI]" not in text
    stale = out / "img" / "stale.png"
    stale.write_bytes(b"x")
    write_report([auto, ga], out)  # the demo's call: a GA run among the runs is the baseline
    assert not stale.exists()
    with pytest.raises(ReportError, match="one run folder"):
        write_report([auto], out, baseline=exp)


def test_llm_and_library_text_is_escaped(evil_run: Path, tmp_path: Path) -> None:
    text = write_report([evil_run], tmp_path / "rep").read_text()
    for s in EVIL:
        assert s not in text
    assert "design &lt;script&gt;alert(1)&lt;/script&gt; now" in text
    assert "answer &lt;img src=x onerror=alert(1)&gt; done" in text
    assert "rule text &lt;img src=x onerror=alert(1)&gt; here" in text
    assert "same arch &lt;script&gt;" in text and "merge" in text  # the merge in the audit timeline
    assert text.count("<script") == 1  # only the report's own load checker


def test_large_llm_audit_gets_its_own_page(evil_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import autorobotist.report.html as report_html

    monkeypatch.setattr(report_html, "LLM_INLINE_CHARS", 0)
    index = write_report([evil_run], tmp_path / "rep")
    page = index.parent / "llm_0.html"
    assert 'href="llm_0.html"' in index.read_text()
    text = page.read_text()
    assert "design &lt;script&gt;alert(1)&lt;/script&gt; now" in text and EVIL[0] not in text
    assert 'href="index.html"' in text and "Content-Security-Policy" in text
    monkeypatch.setattr(report_html, "LLM_INLINE_CHARS", 10**9)
    write_report([evil_run], tmp_path / "rep")  # rewritten inline: the old page goes
    assert not page.exists()
    if CHROMIUM.exists():
        monkeypatch.setattr(report_html, "LLM_INLINE_CHARS", 0)
        write_report([evil_run], tmp_path / "rep")
        dom = _chromium(tmp_path, "--dump-dom", page.as_uri()).stdout
        assert 'data-errors="0"' in dom and '<img src="x"' not in dom and "&lt;img src=x" in dom


def test_report_with_rollout(exp: Path, tmp_path: Path) -> None:
    index = write_report([exp / "walker" / "ga-s0"], tmp_path / "rep", rollouts=True, rollout_steps=25)
    text = index.read_text()
    assert 'id="rollouts"' in text and "NOT the controller behind" in text and "debug run" in text
    gif = index.parent / "img" / "rollout_0.gif"
    with Image.open(gif) as im:
        assert im.n_frames == 26


@needs_chromium
def test_report_renders_in_headless_chromium(exp: Path, tmp_path: Path) -> None:
    index = write_report([exp / "walker" / "auto-s0", exp / "walker" / "ga-s0"], tmp_path / "rep")
    shot = tmp_path / "shot.png"
    r = _chromium(tmp_path, f"--screenshot={shot}", "--window-size=1280,2000", index.as_uri())
    assert shot.exists(), r.stderr[-2000:]
    with Image.open(shot) as im:
        assert im.size == (1280, 2000)
        arr = np.asarray(im.convert("RGB"))
    assert len(np.unique(arr.reshape(-1, 3), axis=0)) > 50  # not blank: text, plots, voxel colours
    assert (arr[:60] < 60).all(axis=-1).mean() > 0.5  # the dark page header is at the top

    run = _chromium(tmp_path, "--enable-logging=stderr", "--v=0", "--dump-dom", "--virtual-time-budget=5000",
                    index.as_uri())
    dom = run.stdout
    assert "Uncaught" not in run.stderr and "ERROR:CONSOLE" not in run.stderr
    body = re.search(r"<body[^>]*>", dom)
    assert body is not None, dom[:500]
    tag = body.group(0)
    assert 'data-images-loaded="true"' in tag and 'data-errors="0"' in tag, tag
    n_img = int(re.search(r'data-images="(\d+)"', tag).group(1))
    assert n_img == len(_srcs(index)) and n_img > 10
    lib = SkillLibrary.load(exp / "walker" / "auto-s0" / "library.json")
    for sid in lib.skills:
        assert f'data-skill="{sid}"' in dom and f">{sid}</code>" in dom
    assert OFFLINE_BANNER in dom

    # negative control: the checker notices a missing image and a remote one the page policy blocks
    broken = index.parent / "broken.html"
    broken.write_text(index.read_text().replace("</main>", '<img src="img/missing.png" alt="">'
                                                "<img src=\"https://example.invalid/x.png\" alt=\"\"></main>"))
    tag = re.search(r"<body[^>]*>", _chromium(tmp_path, "--dump-dom", broken.as_uri()).stdout).group(0)
    assert 'data-images-loaded="false"' in tag and 'data-images-broken="2"' in tag and 'data-errors="0"' not in tag


@needs_chromium
def test_untrusted_text_is_inert_in_chromium(evil_run: Path, tmp_path: Path) -> None:
    index = write_report([evil_run], tmp_path / "rep")
    dom = _chromium(tmp_path, "--dump-dom", "--virtual-time-budget=5000", index.as_uri()).stdout
    tag = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-errors="0"' in tag and 'data-images-loaded="true"' in tag, tag
    assert '<img src="x"' not in dom and "<script>alert(1)</script>" not in dom  # no live element made from text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in dom and "&lt;img src=x onerror=alert(1)&gt;" in dom


def test_templates_autoescape_and_never_opt_out() -> None:
    """Escaping cannot be skipped by omission: autoescape is on, no template or section marks text as safe."""
    import autorobotist.report.html as report_html

    env = report_html._environment()
    folder = Path(report_html.__file__).parent / "templates"
    names = sorted(str(p.relative_to(folder)) for p in folder.rglob("*.j2"))
    assert "report.html.j2" in names and "sections/library.html.j2" in names
    for name in names:
        env.get_template(name)  # every template compiles
        assert env.autoescape is True or env.autoescape(name), name
        text = (folder / name).read_text()
        assert "|safe" not in text.replace(" ", "") and "autoescape false" not in text, name
    sections_src = (Path(report_html.__file__).parent / "sections.py").read_text()
    assert "Markup" not in sections_src and "markupsafe" not in sections_src
    page = report_html.render("sections/curves.html.j2", data={"figs": [{"src": "img/x.png", "alt": EVIL[0]}]})
    assert EVIL[0] not in page and "&lt;script&gt;" in page


def test_templates_refuse_undefined_names() -> None:
    """A misspelt field is an error, never an empty cell."""
    import jinja2

    import autorobotist.report.html as report_html

    with pytest.raises(jinja2.UndefinedError):
        report_html.render("sections/curves.html.j2", data={})
