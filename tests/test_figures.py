"""Every figure the CLI writes, checked as a reader would: no empty panel, no overprinted
labels, no line whose style the legend does not explain."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mc
import pytest

from vine_plan.cli import main

SKIP_GIDS = {"phase", "event", "limit"}  # explained by the phase strip, the events panel, a proxy entry


def _style(line):
    return (mc.to_hex(line.get_color()), str(line.get_linestyle()), str(line.get_marker()))


def figure_problems(fig) -> list[str]:
    """What a reader would complain about in ``fig``."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out = []
    legends = [lg for ax in fig.axes if ax.get_legend() for lg in [ax.get_legend()]] + list(fig.legends)
    labels = {t.get_text() for lg in legends for t in lg.get_texts()}
    explained = set()
    for ax in fig.axes:
        for ln in ax.lines:
            if ln.get_label() in labels:
                explained.add(_style(ln))
    for ax in fig.axes:
        name = ax.get_title() or ax.get_ylabel() or ax.get_label()
        if ax.get_label() == "<colorbar>":
            continue
        if not (ax.lines or ax.patches or ax.collections or ax.images or ax.texts):
            out.append(f"{name}: empty panel")
        for ln in ax.lines:
            if ln.get_gid() in SKIP_GIDS or len(ln.get_xdata()) == 0:
                continue
            if ln.get_label() not in labels and _style(ln) not in explained:
                out.append(f"{name}: a line ({_style(ln)}) the legend does not explain")
        texts = [t for t in ax.texts if t.get_visible() and t.get_text().strip()]
        boxes = [(t.get_text(), t.get_window_extent(r)) for t in texts]
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i][1], boxes[j][1]
                if a.overlaps(b) and a.intersection(a, b).width * a.intersection(a, b).height > 4:
                    out.append(f"{name}: labels {boxes[i][0]!r} and {boxes[j][0]!r} overprint")
        if not ax.get_xlabel() and ax.get_xticklabels() and any(t.get_text() for t in ax.get_xticklabels()):
            if ax.get_label() != "<colorbar>" and not ax.get_yticks().size == 0:
                out.append(f"{name}: x axis without a label")
    return out


@pytest.fixture(autouse=True)
def capture_figures(monkeypatch):
    """Keep each figure the CLI saves, to inspect it."""
    import vine_plan.viz.common as common

    made = []
    real = common.save_figure

    def keep(fig, path):
        made.append(fig)
        problems = figure_problems(fig)
        out = real(fig, path)
        keep.problems.extend(problems)
        return out

    keep.problems = []
    monkeypatch.setattr(common, "save_figure", keep)
    import vine_plan.viz as viz

    monkeypatch.setattr(viz, "save_figure", keep)
    return keep


CALLS = {
    "grasp": ["grasp", "problems/grasp/strawberry.toml", "--plot", "{out}"],
    "grasp_enclosure": ["grasp", "problems/grasp/ball.toml", "--plot", "{out}"],
    "bracing": ["task", "problems/tasks/bracing.toml", "--plot", "{out}"],
    "sequential": ["task", "problems/tasks/sequential_deployment.toml", "--plot", "{out}"],
    "stacking": ["task", "problems/tasks/stacking.toml", "--plot", "{out}"],
    "pipe": ["task", "problems/tasks/pipe_inspection.toml", "--plot", "{out}"],
    "deliver": ["deliver", "problems/delivery/paper_two_payloads.toml", "--plot", "{out}"],
    "deliver_random": ["deliver", "problems/delivery/random_seed1.toml", "--plot", "{out}"],
    "maps": ["maps", "--finger", "fingers_70", "-o", "{out}"],
}


@pytest.mark.parametrize("kind", sorted(CALLS))
def test_each_figure_reads_at_a_glance(kind, tmp_path, capsys, capture_figures):
    out = tmp_path / f"{kind}.png"
    code = main([a.replace("{out}", str(out)) for a in CALLS[kind]])
    capsys.readouterr()
    assert code == 0 and out.stat().st_size > 10_000
    assert capture_figures.problems == [], "\n".join(capture_figures.problems)


def test_the_run_log_figure_reads_at_a_glance(tmp_path, capsys, capture_figures):
    plan, log, out = tmp_path / "p.json", tmp_path / "r.jsonl", tmp_path / "log.png"
    assert main(["grasp", "problems/grasp/strawberry.toml", "-o", str(plan)]) == 0
    main(["run", str(plan), "--fast", "--log", str(log), "--closed-loop",
          "--inject", "following-error@12"])  # fmt: skip
    assert main(["log", "plot", str(log), "-o", str(out)]) == 0
    capsys.readouterr()
    assert capture_figures.problems == [], "\n".join(capture_figures.problems)


def test_the_checker_catches_what_it_claims_to():
    """An unexplained line, an empty panel and two overprinted labels are all reported."""
    import matplotlib.pyplot as plt

    fig, (a, _) = plt.subplots(1, 2)
    a.plot([0, 1], [0, 1], label="shown")
    a.plot([0, 1], [1, 0], "r--")
    a.legend()
    a.text(0.5, 0.5, "one")
    a.text(0.5, 0.5, "two")
    a.set_xlabel("x [mm]")
    problems = figure_problems(fig)
    plt.close(fig)
    assert any("does not explain" in p for p in problems)
    assert any("empty panel" in p for p in problems)
    assert any("overprint" in p for p in problems)
