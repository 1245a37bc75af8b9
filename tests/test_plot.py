"""`ail plot`: aggregation against hand-computed values, figures from real and synthetic
results folders, precise errors, and matplotlib staying an optional, lazy import."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import statistics
import struct
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("matplotlib", reason="ail plot needs the optional extra 'plot' (matplotlib)")

from ail import plot
from ail.cli import main
from ail.results import GAME_COLUMNS, METRIC_COLUMNS
from mdp.domain import load_domain

R2 = math.sqrt(2.0)

# ----------------------------------------------------------------------------------------
# Synthetic results folders
# ----------------------------------------------------------------------------------------

# (condition, seed, game, agent, role, net, cum_net, paid, accepted, end_state, terminal),
# written out of order on purpose: aggregation must go by the game column, not file order.
GAMES: list[tuple[Any, ...]] = [
    ("A", 1, 2, "obs", "observer", 3.0, 6.0, 0.5, 1, 3, 0),
    ("A", 1, 0, "obs", "observer", 1.0, 1.0, 0.5, 1, 5, 1),
    ("A", 1, 1, "obs", "observer", 2.0, 3.0, 0.0, 0, 7, 1),
    ("A", 2, 0, "obs", "observer", 3.0, 3.0, 1.0, 1, 5, 1),
    ("A", 2, 1, "obs", "observer", 0.0, 3.0, 1.0, 1, 5, 1),
    ("A", 2, 2, "obs", "observer", -1.0, 2.0, 0.0, 0, 7, 1),
    ("A", 1, 0, "men", "mentor", 2.0, 2.0, 0.0, 0, 9, 1),
    ("A", 1, 1, "men", "mentor", 2.0, 4.0, 0.0, 0, 9, 1),
    ("A", 1, 2, "men", "mentor", 2.0, 6.0, 0.0, 0, 9, 1),
    ("A", 2, 0, "men", "mentor", 1.0, 1.0, 0.0, 0, 9, 1),
    ("A", 2, 1, "men", "mentor", 1.0, 2.0, 0.0, 0, 9, 1),
    ("A", 2, 2, "men", "mentor", 1.0, 3.0, 0.0, 0, 9, 1),
    ("B", 1, 0, "obs", "observer", 0.0, 0.0, 0.0, 0, 3, 0),
    ("B", 1, 1, "obs", "observer", -1.0, -1.0, 0.0, 0, 3, 0),
    ("B", 1, 2, "obs", "observer", -1.0, -2.0, 0.0, 0, 3, 0),
]


def write_games(path: Path, games: Sequence[tuple[Any, ...]] = GAMES) -> None:
    with path.open("w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, GAME_COLUMNS, lineterminator="\n")
        w.writeheader()
        for cond, seed, game, agent, role, net, cum, paid, acc, end, term in games:
            row = dict.fromkeys(GAME_COLUMNS, "0")
            row.update(
                condition=cond, seed=str(seed), game=str(game), agent=agent, kind=role, role=role,
                net=repr(net), cum_net=repr(cum), paid=repr(paid), accepted=str(acc),
                end_state=str(end), terminal=str(term), env_return=repr(net + paid),
            )  # fmt: skip
            w.writerow(row)


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    with path.open("w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def synthetic_folder(
    root: Path, name: str, domain: str = "maze12", games: Sequence[tuple[Any, ...]] = GAMES
) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "config.toml").write_text(f'name = "{name}"\ndomain = "{domain}"\n', encoding="utf-8")
    write_games(root / "games.csv", games)
    return root


@pytest.fixture
def games(tmp_path: Path) -> tuple[plot.GameRow, ...]:
    write_games(tmp_path / "games.csv")
    return plot.read_games(tmp_path / "games.csv")


def close(a: Sequence[float] | np.ndarray, b: Sequence[float]) -> bool:
    return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float)))


# ----------------------------------------------------------------------------------------
# Aggregation, by hand
# ----------------------------------------------------------------------------------------


def test_cumulative_by_condition_mean_and_sample_sd(games: tuple[plot.GameRow, ...]) -> None:
    got = plot.cumulative_by_condition(games, "obs")
    assert list(got) == ["A", "B"]
    mean, sd = got["A"]
    # seeds 1 and 2: cum_net (1, 3), (3, 3), (6, 2)
    assert close(mean, [2.0, 3.0, 4.0])
    assert close(sd, [R2, 0.0, math.sqrt(8.0)])
    mean_b, sd_b = got["B"]  # one seed: s.d. 0
    assert close(mean_b, [0.0, -1.0, -2.0])
    assert close(sd_b, [0.0, 0.0, 0.0])
    assert "B" not in plot.cumulative_by_condition(games, "men")


def test_combined_and_totals(games: tuple[plot.GameRow, ...]) -> None:
    # combined per seed: seed 1 (1+2, 3+4, 6+6) = (3, 7, 12); seed 2 (4, 5, 5)
    mean, sd = plot.combined_cumulative(games, "A")
    assert close(mean, [3.5, 6.0, 8.5])
    assert close(sd, [math.sqrt(0.5), R2, math.sqrt(24.5)])
    assert close(plot.combined_final(games, "A"), [8.5, math.sqrt(24.5)])
    paid = plot.run_totals(games, "obs", "paid")  # per run: 1.0 and 2.0
    assert close(paid["A"], [1.5, math.sqrt(0.5)])
    assert close(paid["B"], [0.0, 0.0])
    assert close(plot.final_cumulative(games, "obs")["A"], [4.0, math.sqrt(8.0)])
    per_agent = plot.cumulative_by_agent(games, "A")
    assert list(per_agent) == ["obs", "men"]
    assert close(per_agent["men"][0], [1.5, 3.0, 4.5])


def test_mean_net_per_game(games: tuple[plot.GameRow, ...]) -> None:
    table = plot.mean_net_per_game(games)
    # obs in A: seed 1 mean (1+2+3)/3 = 2, seed 2 mean (3+0-1)/3 = 2/3
    m, s = table["A"]["obs"]
    assert m == pytest.approx(4.0 / 3.0)
    assert s == pytest.approx((4.0 / 3.0) / R2)
    assert table["A"]["men"] == pytest.approx((1.5, math.sqrt(0.5)))
    assert table["B"]["obs"] == pytest.approx((-2.0 / 3.0, 0.0))


def test_end_state_shares_of_the_last_games(games: tuple[plot.GameRow, ...]) -> None:
    # last 2 games: seed 1 -> 7, no terminal; seed 2 -> 5, 7
    assert plot.end_state_shares(games, "obs", last=2)["A"] == pytest.approx(
        {7: 0.5, 5: 0.25, None: 0.25}
    )
    # all 3 games: seed 1 -> 5, 7, none; seed 2 -> 5, 5, 7
    assert plot.end_state_shares(games, "obs", last=3)["A"] == pytest.approx(
        {5: 0.5, 7: 1 / 3, None: 1 / 6}
    )
    assert plot.end_state_shares(games, "obs", last=3)["B"] == {None: 1.0}


def test_end_state_labels_name_the_terminal_and_its_reward() -> None:
    d = load_domain("maze12")  # T (+3) at the top, t (+0.5) at lower right
    high = d.state_of("observer", (0, 5))
    low = d.state_of("observer", (11, 7))
    assert plot.end_state_label(d, high).startswith("T (+3)")
    assert plot.end_state_label(d, low).startswith("t (+0.5)")
    assert "step limit" in plot.end_state_label(d, None)
    assert plot.end_state_label(None, 17) == "state 17"


def test_metric_by_demos_takes_the_first_game_with_n_demonstrations() -> None:
    rows = []
    for seed, demos, vod in ((1, [0, 1, 1, 2], [4.0, 3.0, 2.5, 1.0]),
                             (2, [0, 1, 2, 3], [5.0, 2.0, 1.5, 0.5])):  # fmt: skip
        for g, (n, v) in enumerate(zip(demos, vod, strict=True)):
            rows.append(plot.MetricRow("c", seed, g, "obs", "demos_at_start", float(n)))
            rows.append(plot.MetricRow("c", seed, g, "obs", "vod", v))
    rows.append(plot.MetricRow("other", 1, 0, "obs", "vod", 99.0))
    x, mean, sd = plot.metric_by_demos(rows, "obs", "vod", "c")
    assert close(x, [0, 1, 2, 3])
    assert close(mean, [4.5, 2.5, 1.25, 0.5])
    assert close(sd, [math.sqrt(0.5), math.sqrt(0.5), math.sqrt(0.125), 0.0])
    # without demos_at_start, x is the game index
    no_demos = [m for m in rows if m.metric == "vod" and m.condition == "c"]
    x2, mean2, _ = plot.metric_by_demos(no_demos, "obs", "vod", "c")
    assert close(x2, [0, 1, 2, 3])
    assert close(mean2, [4.5, 2.5, 2.0, 0.75])


def test_a_demonstration_count_that_is_no_number_is_left_out_with_a_warning() -> None:
    """An agent reports its own metrics: a ``demos_at_start`` of inf or NaN (an attacker
    review's observer) made ``ail plot`` fail for the whole run (OverflowError)."""
    rows = [plot.MetricRow("c", 1, 0, "obs", "demos_at_start", 0.0),
            plot.MetricRow("c", 1, 0, "obs", "vod", 4.0)]  # fmt: skip
    for g, bad in ((1, math.inf), (2, math.nan)):
        rows += [plot.MetricRow("c", 1, g, "obs", "demos_at_start", bad),
                 plot.MetricRow("c", 1, g, "obs", "vod", 1.0)]  # fmt: skip
    with pytest.warns(plot.PlotWarning, match="2 game"):
        x, mean, _ = plot.metric_by_demos(rows, "obs", "vod", "c")
    assert close(x, [0]) and close(mean, [4.0])


def test_settings_of_prefer_the_condition_override(tmp_path: Path) -> None:
    from ail.config import parse_experiment

    text = """
name = "t"
domain = "open10"
games = 2
[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
delta = 0.9
[[conditions]]
name = "low"
[conditions.agents.observer]
observer.delta = 0.1
[[conditions]]
name = "base"
"""
    res = plot.Results(tmp_path, "t", {}, (), experiment=parse_experiment(text))
    low, base = plot.settings_of(res, "low", "observer"), plot.settings_of(res, "base", "observer")
    assert low is not None and base is not None
    assert (low.observer.delta, base.observer.delta) == (0.1, 0.9)
    assert low.observer.pricing == "bayes"  # not overridden: the default
    assert plot.settings_of(res, "low", "nobody") is None
    assert plot.settings_of(res, "nowhere", "observer") is None
    assert plot.settings_of(plot.Results(tmp_path, "t", {}, ()), "low", "observer") is None


def test_state_grid_places_values_and_leaves_nan_elsewhere() -> None:
    rows = [
        plot.StateRow("c", 1, 0, "obs", 0, 0, 0, {"vod": 1.0}),
        plot.StateRow("c", 1, 0, "obs", 1, 2, 0, {"vod": 2.0}),
        plot.StateRow("c", 1, 0, "obs", 1, 1, 1, {"vod": 9.0}),  # another aux layer
        plot.StateRow("c", 1, 5, "obs", 0, 1, 0, {"vod": 9.0}),  # another game
    ]
    g = plot.state_grid(rows, (2, 3), "vod", condition="c", seed=1, agent="obs", game=0)
    assert g[0, 0] == 1.0 and g[1, 2] == 2.0
    assert np.isnan(g).sum() == 4


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=0, max_size=6),
        min_size=1,
        max_size=5,
    )
)
def test_mean_sd_matches_statistics_per_index(runs: list[list[float]]) -> None:
    mean, sd = plot.mean_sd(runs)
    width = max(len(r) for r in runs)
    assert mean.shape == sd.shape == (width,)
    for i in range(width):
        vals = [r[i] for r in runs if len(r) > i]
        assert mean[i] == pytest.approx(statistics.fmean(vals), abs=1e-9)
        ref = statistics.stdev(vals) if len(vals) > 1 else 0.0
        assert sd[i] == pytest.approx(ref, rel=1e-9, abs=1e-7)


# ----------------------------------------------------------------------------------------
# Reading errors
# ----------------------------------------------------------------------------------------


def test_missing_column_names_the_file_and_the_column(tmp_path: Path) -> None:
    path = tmp_path / "games.csv"
    write_csv(path, [c for c in GAME_COLUMNS if c != "cum_net"], [])
    with pytest.raises(plot.PlotError, match=r"games\.csv: missing column\(s\) cum_net"):
        plot.read_games(path)


def test_bad_number_names_line_and_column(tmp_path: Path) -> None:
    write_games(tmp_path / "games.csv", GAMES[:3])
    text = (tmp_path / "games.csv").read_text().splitlines()
    header = text[0].split(",")
    fields = text[2].split(",")
    fields[header.index("net")] = "lots"
    text[2] = ",".join(fields)
    (tmp_path / "games.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(
        plot.PlotError, match=r"games\.csv:3: column 'net': Expected float, got 'lots'"
    ):
        plot.read_games(tmp_path / "games.csv")


def test_negative_game_is_rejected(tmp_path: Path) -> None:
    write_csv(tmp_path / "metrics.csv", METRIC_COLUMNS, [("c", 1, -2, "obs", "vod", 1.0)])
    with pytest.raises(plot.PlotError, match=r"metrics\.csv:2: column 'game'.*>= 0"):
        plot.read_metrics(tmp_path / "metrics.csv")


def test_not_a_results_folder(tmp_path: Path) -> None:
    with pytest.raises(plot.PlotError, match=r"no games\.csv"):
        plot.plot_results(tmp_path)
    with pytest.raises(plot.PlotError, match="no such folder"):
        plot.plot_results(tmp_path / "nope")
    (tmp_path / "file").write_text("")
    with pytest.raises(plot.PlotError, match="a file, not a folder"):
        plot.plot_results(tmp_path / "file")


# ----------------------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------------------


def png_size(path: Path) -> tuple[int, int]:
    """Width and height from the PNG header (signature, then the IHDR chunk)."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert head[12:16] == b"IHDR"
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def colours(path: Path) -> int:
    import matplotlib.image

    img = np.round(matplotlib.image.imread(path) * 255).astype(np.uint32)
    packed = img[..., 0] << 16 | img[..., 1] << 8 | img[..., 2]  # RGB as one integer
    return len(np.unique(packed))


@pytest.fixture(scope="module")
def fig2b_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fig2b")
    args = ["sim", "fig2b", "--seeds", "2", "--games", "6", "--out", str(out), "--quiet"]
    assert main(args) == 0
    return out


def test_plot_results_on_a_real_fig2b_run(fig2b_run: Path) -> None:
    paths = plot.plot_results(fig2b_run)
    names = ["fig2b_cumulative.png", "fig2b_end_states.png", "fig2b_map.png"]
    assert [p.name for p in paths] == names
    assert all(p.parent == fig2b_run for p in paths)
    # figsize × dpi: 8 × 5 in and 6 × 4 in at 120 dpi
    assert png_size(paths[0]) == (8 * plot.DPI, 5 * plot.DPI)
    assert png_size(paths[1]) == (6 * plot.DPI, 4 * plot.DPI)
    assert all(colours(p) > 20 for p in paths)  # drawn lines and text, not a blank canvas


def test_cmd_plot_writes_into_out(fig2b_run: Path, tmp_path: Path) -> None:
    parser = argparse.ArgumentParser(prog="ail")
    plot.add_plot_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["plot", str(fig2b_run), "--out", str(tmp_path / "figs")])
    assert plot.cmd_plot(args) == 0
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "fig2b_cumulative.png",
        "fig2b_end_states.png",
        "fig2b_map.png",
    ]


def test_cmd_plot_reports_a_bad_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = argparse.Namespace(results=tmp_path / "missing", out=None)
    assert plot.cmd_plot(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("ail plot: error: ") and "missing" in err


def maze12_states(games: Sequence[int]) -> list[tuple[Any, ...]]:
    """Per-state long rows on maze12's cells: vod = row + col, the mentor going north."""
    d = load_domain("maze12")
    rows = []
    for g in games:
        for s, (r, c) in enumerate(d.cells):
            key = ("demo", 1, g, "obs", s, int(r), int(c), 0)
            maps = {
                "demos": g + 1, "mentor_action": 0 if c == 0 else -1, "mentor_reach": 1.0,
                "regret": float(r - c), "relevance": float(r * c), "vod": float(r + c),
            }  # fmt: skip
            rows += [(*key, name, value) for name, value in maps.items()]
    return rows


STATE_HEADER = (
    "condition", "seed", "game", "agent", "state", "row", "col", "aux", "map", "value",
)  # fmt: skip


def test_fig3_heatmaps_from_a_synthetic_states_csv(tmp_path: Path) -> None:
    folder = synthetic_folder(tmp_path / "r", "fig3")
    write_csv(folder / "states.csv", STATE_HEADER, maze12_states([0, 19]))
    paths = plot.plot_results(folder)
    assert [p.name for p in paths] == ["fig3_maps.png", "fig3_map.png"]
    w, h = png_size(paths[0])
    # 3 maps × 2 games on a square grid: (3.6·3 + 0.8) × (3.2·2 + 0.9) in
    assert (w, h) == (round(11.6 * plot.DPI), round(7.3 * plot.DPI))
    assert colours(paths[0]) > 50


def test_the_name_fig3_without_states_csv_gets_the_generic_overlay(tmp_path: Path) -> None:
    res = plot.load_results(synthetic_folder(tmp_path / "r", "fig3"))
    assert plot.figure_kind(res) == "generic"
    assert list(plot.PLOTTERS["generic"](res)) == ["cumulative"]


def test_fig4_single_seed_and_unknown_domain(tmp_path: Path) -> None:
    rows = [
        (cond, 1, g, agent, "both", net, (g + 1) * net, 0.0, 0, 0, 1)
        for cond, scale in (("control", 1.0), ("side_payments", 2.0))
        for agent, net in (("alpha", 1.0 * scale), ("beta", 0.5 * scale))
        for g in range(4)
    ]
    folder = synthetic_folder(tmp_path / "r", "fig4", domain="no_such_map", games=rows)
    res = plot.load_results(folder)
    assert res.domain is None
    # combined after 4 games: control 4·1.5 = 6, side payments 4·3 = 12
    assert plot.combined_final(res.games, "control") == (6.0, 0.0)
    assert plot.combined_final(res.games, "side_payments") == (12.0, 0.0)
    paths = plot.plot_results(folder, tmp_path / "out")
    assert [p.name for p in paths] == ["fig4_cumulative.png"]
    assert png_size(paths[0]) == (10 * plot.DPI, 5 * plot.DPI)


def test_unknown_experiment_gets_the_generic_plot(tmp_path: Path) -> None:
    folder = synthetic_folder(tmp_path / "r", "my_study")
    names = [p.name for p in plot.plot_results(folder)]
    assert names == ["my_study_cumulative.png", "my_study_map.png"]


# ----------------------------------------------------------------------------------------
# matplotlib is optional and lazy
# ----------------------------------------------------------------------------------------


def test_missing_matplotlib_is_a_precise_error(
    fig2b_run: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import raises ImportError
    with pytest.raises(plot.PlotDependencyError, match=r"active-imitation\[plot\]"):
        plot.plot_results(fig2b_run)
    assert plot.cmd_plot(argparse.Namespace(results=fig2b_run, out=None)) == 2
    assert "needs matplotlib" in capsys.readouterr().err


def test_importing_ail_plot_does_not_import_matplotlib() -> None:
    code = "import sys, ail.plot, ail.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------------------
# Figures by the results' shape, maps, overlays, stale figures, short runs
# ----------------------------------------------------------------------------------------


def shaped_games(
    conditions: Sequence[str],
    agents: Sequence[tuple[str, str]],
    net: Any = lambda cond, agent, seed, game: 1.0,
    *,
    seeds: Sequence[int] = (1, 2),
    n_games: int = 3,
) -> list[tuple[Any, ...]]:
    """games.csv rows for every (condition, seed, agent, game); ``net(c, a, seed, g)``."""
    rows = []
    for c in conditions:
        for seed in seeds:
            for a, kind in agents:
                cum = 0.0
                for g in range(n_games):
                    v = float(net(c, a, seed, g))
                    cum += v
                    rows.append((c, seed, g, a, kind, v, cum, 0.0, 0, 0, 1))
    return rows


PD_CONDS = ("both_demonstrate", "black_demonstrates", "white_demonstrates", "both_watch")
# per game, relative to both watching (which nets -1.0): R = -0.1, T = +0.3, S = -0.4
PD_NET = {
    ("both_demonstrate", "black"): -1.1, ("both_demonstrate", "white"): -1.1,
    ("white_demonstrates", "black"): -0.7, ("black_demonstrates", "white"): -0.7,
    ("black_demonstrates", "black"): -1.4, ("white_demonstrates", "white"): -1.4,
    ("both_watch", "black"): -1.0, ("both_watch", "white"): -1.0,
}  # fmt: skip


def pd_folder(root: Path, name: str = "my_pd", extra: Sequence[str] = ()) -> Path:
    conds = (*PD_CONDS, *extra)
    rows = shaped_games(
        conds,
        [("black", "both"), ("white", "both")],
        lambda c, a, seed, g: PD_NET.get((c, a), -0.5) + 0.01 * seed,
    )
    return synthetic_folder(root, name, domain="flags", games=rows)


def test_figures_follow_the_shape_of_the_results_not_the_name(tmp_path: Path) -> None:
    obs_men = [("observer", "observer"), ("mentor", "mentor")]
    both = [("alpha", "both"), ("beta", "both")]
    cases = {
        "fig2b": shaped_games(["side_payments", "control"], obs_men),
        "fig4": shaped_games(["control", "side_payments"], both),
        "fig2c": shaped_games(["delta_0.1", "delta_0.5", "delta_0.9"], obs_men),
        "generic": shaped_games(["fast", "slow"], obs_men),
    }
    for kind, rows in cases.items():
        folder = synthetic_folder(tmp_path / kind, f"custom_{kind}", games=rows)
        assert plot.figure_kind(plot.load_results(folder)) == kind
    # a custom experiment shaped like fig2b gets fig2b's figures
    res = plot.load_results(tmp_path / "fig2b")
    assert list(plot.PLOTTERS[plot.figure_kind(res)](res)) == ["cumulative", "end_states"]
    assert plot.figure_kind(plot.load_results(pd_folder(tmp_path / "pd"))) == "flags"


def test_generic_overlays_the_conditions_one_line_each(tmp_path: Path) -> None:
    conds = ["fast", "slow", "medium"]
    rows = shaped_games(conds, [("observer", "observer"), ("mentor", "mentor")])
    res = plot.load_results(synthetic_folder(tmp_path / "r", "study", games=rows))
    fig = plot.plot_generic(res)["cumulative"]
    assert len(fig.axes) == 2  # one axes per agent, every condition on it
    for ax in fig.axes:
        labels = [ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        assert labels == conds
        legend = ax.get_legend()
        assert legend is not None
        assert [t.get_text() for t in legend.get_texts()][: len(conds)] == conds


def test_one_shot_payoffs_by_hand_and_as_the_claims_compute_them(tmp_path: Path) -> None:
    from ail.experiments.flags.claims import payoffs as claims_payoffs

    res = plot.load_results(pd_folder(tmp_path / "r", "flags"))
    pay = plot.one_shot_payoffs(res.games)
    for k, v in {"T": 0.3, "R": -0.1, "P": 0.0, "S": -0.4}.items():
        assert pay[k]["mean"] == pytest.approx([v, v])
        assert pay[k]["black"] == pytest.approx([v, v])
    ref = claims_payoffs(res)
    for k in ("T", "R", "S"):
        assert pay[k]["mean"] == pytest.approx(ref[k])
    with pytest.raises(plot.PlotError, match="both_demonstrate"):
        plot.one_shot_payoffs(res.games[:3])


def _is_blue(rgba: Sequence[float]) -> bool:
    return rgba[2] > rgba[0] + 0.15


def _is_red(rgba: Sequence[float]) -> bool:
    return rgba[0] > rgba[2] + 0.15


def test_flags_payoffs_are_the_2x2_matrix_coloured_by_sign(tmp_path: Path) -> None:
    res = plot.load_results(pd_folder(tmp_path / "r", "flags"))
    fig = plot.payoff_matrix_figure(res.games, "flags")
    cells = {p.get_gid(): p.get_facecolor() for p in fig.axes[0].patches}
    assert sorted(cells) == ["payoff_P", "payoff_R", "payoff_S", "payoff_T"]
    assert _is_blue(cells["payoff_T"])  # +0.3: a gain
    assert _is_red(cells["payoff_R"]) and _is_red(cells["payoff_S"])  # losses
    assert tuple(cells["payoff_P"]) == (1.0, 1.0, 1.0, 1.0)  # the reference, 0
    # the legend's colours are the cells' colours
    legend = fig.axes[0].get_legend()
    assert legend is not None
    key = dict(zip([t.get_text() for t in legend.get_texts()], legend.legend_handles, strict=True))
    assert key["gain"] is not None and _is_blue(key["gain"].get_facecolor())
    assert key["loss"] is not None and _is_red(key["loss"].get_facecolor())
    assert plot.sign_color(0.0, 1.0) == (1.0, 1.0, 1.0, 1.0)


def test_flags_cumulative_panels_are_a_grid(tmp_path: Path) -> None:
    extra = ("side_payments", "control", "cheater_vs_grim")
    res = plot.load_results(pd_folder(tmp_path / "r", "flags", extra=extra))
    fig = plot.plot_flags(res)["cumulative"]
    assert len(fig.axes) == 7
    rows = {round(ax.get_position().y0, 3) for ax in fig.axes}
    assert len(rows) == 3  # 3 + 3 + 1, not one row of seven
    w, h = fig.get_size_inches()
    assert w < 2 * h


def wall_cells(name: str) -> int:
    d = load_domain(name)
    walls = {s.symbol for s in d.legend if s.kind == "wall"}
    return sum(ch in walls for row in d.grid for ch in row)


@pytest.mark.parametrize("name", ["maze12", "flags", "machine_shop"])
def test_map_figure_draws_every_wall_start_terminal_and_warp(name: str) -> None:
    d = load_domain(name)
    ax = plot.map_figure(d).axes[0]
    gids = [a.get_gid() for a in (*ax.patches, *ax.get_lines())]
    kinds = {s.symbol: s.kind for s in d.legend}
    count = {k: sum(kinds[ch] == k for row in d.grid for ch in row) for k in set(kinds.values())}
    assert gids.count("wall") == wall_cells(name) > 0
    assert gids.count("terminal") == count.get("terminal", 0)
    assert gids.count("warp") == count.get("warp", 0) == len(plot.warp_targets(d))
    assert gids.count("flag") == count.get("flag", 0)
    assert gids.count("start") >= count["start"]
    if len(d.partitions) > 1:
        assert gids.count("partition") > 0
    if count.get("warp", 0) <= plot.MAP_ARROWS_UP_TO:
        assert gids.count("warp_arrow") == count.get("warp", 0)


def test_warp_targets_resolve_to_the_warps_own_partition() -> None:
    d = load_domain("machine_shop")  # to=1,2,3,4: back to the start of its own machine
    assert d.regions is not None
    regions = d.regions
    for (r, c), (r2, c2) in plot.warp_targets(d).items():
        assert regions[r][c] == regions[r2][c2]
        assert d.grid[r2][c2] in "1234"
    assert set(plot.warp_targets(load_domain("maze12")).values()) == {(11, 0)}


def test_ail_plot_map_draws_any_domain_by_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plot", "--map", "open10", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "open10_map.png").is_file()
    assert capsys.readouterr().out.strip() == str(tmp_path / "open10_map.png")
    assert main(["plot", "--map", "no_such_domain", "--out", str(tmp_path)]) == 2
    assert "unknown domain 'no_such_domain'" in capsys.readouterr().err
    assert main(["plot"]) == 2
    assert "DIR or --map" in capsys.readouterr().err
    assert main(["plot", str(tmp_path), "--map", "open10"]) == 2  # both: which one?
    assert "one of them" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["plot", "--map", "open10", "--out", str(tmp_path / "file")]) == 2
    assert "must be a folder" in capsys.readouterr().err


def test_a_reused_out_folder_keeps_no_stale_figure(tmp_path: Path) -> None:
    out = tmp_path / "figs"
    out.mkdir()
    stale = out / "study_payoffs.png"  # of an earlier run of this experiment
    kept = [out / "study_notes.png", out / "other_payoffs.png", out / "study_cumulative.txt"]
    for p in (stale, *kept):
        p.write_bytes(b"x")
    removed: list[Path] = []
    folder = synthetic_folder(tmp_path / "r", "study", domain="no_such_map")  # no map: faster
    written = plot.plot_results(folder, out, on_remove=removed.append)
    assert [p.name for p in written] == ["study_cumulative.png"]
    assert removed == [stale] and not stale.exists()
    assert all(p.exists() for p in kept)  # not this command's files: untouched
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [p.name for p in kept] + [p.name for p in written]
    )


@pytest.fixture(scope="module")
def fig3_short(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fig3")
    args = ["sim", "fig3", "--seeds", "1", "--games", "5", "--out", str(out), "--quiet"]
    assert main(args) == 0
    return out


def test_fig3_short_run_keeps_every_row_and_says_why(
    fig3_short: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = plot.load_results(fig3_short)
    assert {s.game for s in res.states} == {0}  # record_games = [0, 19], 5 games played
    with pytest.warns(plot.PlotWarning, match=r"game\(s\) 20 .* the run has 5 games"):
        fig = plot.plot_fig3(res)["maps"]
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any(lab.startswith("after game 1\n") for lab in labels)
    assert any(lab.startswith("after game 20\n(not recorded)") for lab in labels)
    assert main(["plot", str(fig3_short), "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "ail plot: warning:" in err and "game(s) 20" in err
    assert (tmp_path / "fig3_maps.png").is_file() and (tmp_path / "fig3_map.png").is_file()


# ----------------------------------------------------------------------------------------
# The learned route on the map figure
# ----------------------------------------------------------------------------------------


def test_trace_route_ends_at_a_terminal_a_loop_or_a_state_without_an_action() -> None:
    from scipy.sparse import csr_matrix

    # 4 states, 2 actions; rows a*S + s. Action 0: 0 -> 1 (0.8) or 2 (0.2), 1 -> 3,
    # 2 -> 2. Action 1: 0 -> 2 for sure, 2 -> 0. State 3 is terminal (an empty row).
    dense = np.zeros((8, 4))
    dense[0, [1, 2]] = 0.8, 0.2
    dense[1, 3] = 1.0
    dense[2, 2] = 1.0
    dense[4 + 0, 2] = 1.0
    dense[4 + 2, 0] = 1.0
    T = csr_matrix(dense)
    terminal = [False, False, False, True]
    assert plot.trace_route(T, terminal, [0, 0, 0, -1], 0, 10) == ([0, 1, 3], "terminal")
    assert plot.trace_route(T, terminal, [1, 0, 1, -1], 0, 10) == ([0, 2, 0], "loop")
    assert plot.trace_route(T, terminal, [0, -1, 0, -1], 0, 10) == ([0, 1], "no action")
    assert plot.trace_route(T, terminal, [0, 0, 0, -1], 0, 1) == ([0, 1], "max_steps")


def test_the_map_figure_draws_each_observers_learned_route(tmp_path: Path) -> None:
    # open10: the observer starts at the lower left (9, 0), nothing in the way. Greedy
    # action E everywhere: the route runs along row 9 to the east wall, where E leaves it
    # in place (most likely), a loop. In condition B, N everywhere: up column 0 to (0, 0).
    d = load_domain("open10")
    games = [("A", 1, 0, "obs", "observer", 0.0, 0.0, 0.0, 0, 0, 1),
             ("B", 1, 0, "obs", "observer", 0.0, 0.0, 0.0, 0, 0, 1)]  # fmt: skip
    folder = synthetic_folder(tmp_path / "r", "routes", domain="open10", games=games)
    rows = []
    for cond, action in (("A", 2), ("B", 0)):
        for r in range(10):
            for c in range(10):
                s = d.state_of("observer", (r, c))
                rows.append((cond, 1, 0, "obs", s, r, c, 0, "action", action))
    write_csv(folder / "states.csv", STATE_HEADER, rows)
    res = plot.load_results(folder)
    routes = plot.learned_routes(res)
    assert [(r.condition, r.agent, r.game, r.ends) for r in routes] == [
        ("A", "obs", 0, "loop"), ("B", "obs", 0, "loop")]  # fmt: skip
    assert routes[0].cells == (*((9, c) for c in range(10)), (9, 9))
    assert routes[1].cells == (*((r, 0) for r in range(9, -1, -1)), (0, 0))
    fig = plot.map_figure(d, routes)
    lines = [a for a in fig.axes[0].get_lines() if a.get_gid() == "route"]
    assert len(lines) == 2 * 10  # one segment per step
    labels = [t.get_text().replace("\n", " ") for t in fig.legends[0].get_texts()]  # wrapped
    # a 64-character name wraps (unwrapped it squeezed the grid to a few pixels)
    long = dataclasses.replace(routes[0], agent="o" * 64)
    texts = [t.get_text() for t in plot.map_figure(d, [long]).legends[0].get_texts()]
    assert any("o" * 30 in t for t in texts)
    assert max(len(line) for t in texts for line in t.split("\n")) <= plot.LEGEND_WRAP
    assert "learned route of obs (A, seed 1, after game 1)" in labels
    paths = plot.plot_results(folder)
    assert "routes_map.png" in [p.name for p in paths]


def test_no_route_without_a_recorded_action_map(tmp_path: Path) -> None:
    folder = synthetic_folder(tmp_path / "r", "fig3")
    write_csv(folder / "states.csv", STATE_HEADER, maze12_states([0]))
    assert plot.learned_routes(plot.load_results(folder)) == []


def test_an_unfinished_run_is_drawn_as_its_experiment_and_said_so(
    fig2b_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A fig2b folder interrupted before its control condition was drawn as Fig. 2(d)
    (one condition, a VOD per game), silently: its figures follow its experiment's
    conditions, and `ail plot` says the run is unfinished."""
    import json
    import shutil

    part = tmp_path / "part"
    shutil.copytree(fig2b_run, part)
    lines = (part / "games.csv").read_text().splitlines(keepends=True)
    (part / "games.csv").write_text("".join(x for x in lines if not x.startswith("control,")))
    summary = json.loads((part / "summary.json").read_text())
    (part / "summary.json").write_text(json.dumps({**summary, "status": "interrupted"}))
    assert plot.figure_kind(plot.load_results(part)) == "fig2b"
    assert plot.cmd_plot(argparse.Namespace(results=part, out=tmp_path / "figs")) == 0
    assert "is interrupted: the figures show only the games played so far" in (
        capsys.readouterr().err
    )
