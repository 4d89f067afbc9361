"""Physics checks on the committed production DEM tables (every table of dem_tables/ but
the smoke run's).

Each check recomputes its number from the table's columns, not from the metadata's
summary, except where it says so. A table that claims to be steady must be; one that does
not (a run stopped while the decks were still filling) must record its accumulation
correctly, and must not be the default table.
"""
import csv
import math

import numpy as np
import pytest

from vibscreen.dem_catalogue import available_tables, default_table_path, load_table, tables_dir

NAMES = [n for n in available_tables() if n != "smoke"]
pytestmark = pytest.mark.skipif(not NAMES, reason="no production table is committed in "
                                                  "dem_tables/ (only the smoke run's)")
G = 9.81


@pytest.fixture(scope="module", params=NAMES or ["none"])
def name(request):
    return request.param


@pytest.fixture(scope="module")
def table(name):
    return load_table(name)


@pytest.fixture(scope="module")
def cols(name):
    with open(tables_dir() / name / "forces.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    names = rows[0]
    data = np.array(rows[1:], dtype=float)
    return {n: data[:, i] for i, n in enumerate(names)}


def test_window_is_steady_or_says_it_is_not(name, table, cols):
    assert table.n_periods >= 32
    spp = table.metadata["sampling"]["samples_per_period"]
    assert cols["t_s"].size == table.n_periods * spp
    m = cols["ore_mass_kg"].reshape(table.n_periods, spp).mean(axis=1)
    rate = np.polyfit(np.arange(m.size) / table.frequency_hz, m, 1)[0]
    loop = table.metadata["loop"]
    assert rate == pytest.approx(loop["accumulation_kg_s"], rel=1e-6, abs=1e-9)
    limit = 0.05 * table.metadata["run"]["feed_kg_s"]
    assert loop["max_accumulation_kg_s"] == pytest.approx(limit, rel=1e-12)
    if table.steady:
        # per-period ore mass within the band of its mean, and outflow balancing the feed
        assert np.max(np.abs(m / m.mean() - 1.0)) <= loop["band"]
        assert abs(rate) <= limit
    else:
        assert abs(rate) > limit or np.max(np.abs(m / m.mean() - 1.0)) > loop["band"]
        assert default_table_path() is None or default_table_path().name != name


def test_mean_vertical_force_is_the_ore_weight(cols):
    weight = G * cols["ore_mass_kg"].mean()
    mean_fy = cols["Fy_dem_N"].mean()
    # the 5 %; the feed landing (its momentum flux, ~2 %) is inside it
    assert -mean_fy == pytest.approx(weight, rel=0.05)
    assert cols["Fy_model_N"].mean() == pytest.approx(12.0 * mean_fy, rel=1e-9)


def test_upward_force_stays_within_the_wedged_sphere_bound(table, cols):
    """Free ore can only push on the decks (contacts are repulsive) or rub on the walls.
    The upward force comes from spheres wedged in slots, which move with the deck and pull
    it up when it accelerates downwards faster than g: m_wedged (a_peak - g) if rigidly
    attached. The wedged mass is a geometric estimate from dumps and the spheres around
    them are not rigid, so the stated bound is empirical: twice that, plus 2 % of the ore
    weight for the walls' friction (the production run reached 1.55 times the rigid value)."""
    w = table.metadata["checks"]["weight"]
    bound = 2.0 * w["wedged_pull_up_bound_N"] + 0.02 * G * cols["ore_mass_kg"].mean()
    assert cols["Fy_dem_N"].max() <= bound


def test_spectrum_peaks_at_running_speed_with_harmonics(table, cols):
    fy = cols["Fy_model_N"]
    n_periods = table.n_periods
    amp = 2.0 * np.abs(np.fft.rfft(fy - fy.mean())) / fy.size
    orders = np.arange(amp.size) / n_periods
    k1 = n_periods
    assert int(np.argmax(amp[1:]) + 1) == k1           # the largest oscillation is 1X
    harmonic = np.isclose(orders % 1.0, 0.0) & (orders > 0)
    floor = np.median(amp[1:][~harmonic[1:]])          # the non-synchronous grass
    for order in (2, 3):
        assert amp[order * n_periods] > 5.0 * floor, order


def test_replay_repeats_whole_periods(table):
    period = table.period_total_s
    assert period * table.frequency_hz == pytest.approx(table.n_periods, abs=1e-9)
    for t in (0.0137, 0.5, 1.234):
        a = table.force_at(t)
        b = table.force_at(t + period)
        assert b == pytest.approx(a, rel=1e-9, abs=1e-6)


def test_a_bed_bouncing_at_half_the_drive_frequency_loops_in_phase(table, cols):
    """A table whose F_y alternates from period to period (a 0.5X above a tenth of its 1X:
    the 150 % bed of the 19 mm family) must loop over an even number of periods, or the
    replay flips that alternation at every seam. Read on the first even number of periods
    so the half order sits on a bin."""
    fy_all = cols["Fy_model_N"]
    spp = fy_all.size // table.n_periods
    n_even = table.n_periods // 2 * 2
    fy = fy_all[: n_even * spp]
    amp = 2.0 * np.abs(np.fft.rfft(fy - fy.mean())) / fy.size
    half, one = amp[n_even // 2], amp[n_even]
    if half > 0.1 * one:
        assert table.n_periods % 2 == 0, (half, one)
        # the periods on either side of the seam follow the loop's alternation
        per = fy_all.reshape(table.n_periods, spp).mean(axis=1)
        pattern = np.sign(per - per.mean()) * (-1.0) ** np.arange(per.size)
        majority = np.sign(pattern.sum())
        assert pattern[0] == majority and pattern[-1] == majority


def test_case1_ore_from_the_same_window(table, cols):
    c1 = table.metadata["case1_ore"]
    assert c1["n_dumps"] >= 4
    # the dumps and the sampled mass use the same "on the decks" region
    assert c1["M_ore_kg"] == pytest.approx(12.0 * cols["ore_mass_kg"].mean(), rel=0.05)
    for key in ("I_ore_kg_m2", "a_ore_m", "h_ore_m"):
        assert math.isfinite(c1[key])
    # the ore's cm lies on the screen between the supports' ends, above the lower deck
    assert 0.0 < c1["a_ore_m"] < 2.054 + 3.896 + 1.065 + 1.220
    assert c1["I_ore_kg_m2"] > 0.0


def test_partition_ledger_balances_the_feed_in_the_window(table):
    """Particle by particle over the window: every particle in the box at its start or fed
    since is in the box at its end or left by one outlet (at most 1 in 2 000 lost: spheres
    that cross an outlet plane at its edge, the slice's side boundary, leave the box
    uncounted, 1 of 10 724, 1 of 6 032 and 2 of 8 598 on the shipped runs; an outlet that
    did not count would lose thousands; none counted twice); the particles fed
    are the insertions LIGGGHTS logged; per class the counts close exactly; the particles
    fed are the configured rate's within 2 % (insert/stream's batches round it: -0.6 to
    +0.7 % measured on the shipped runs) and each class's share of them is its configured
    share within 4 binomial sigmas (insert/stream's "exact" distribution is closer than a
    binomial draw). The fed mass is not checked on its own: with a handful of 0.6 kg
    spheres of 76 mm in a short window its scatter is the 76 mm count's (-4.9 % on the
    coarse 50 % run, 1.4 sigma of that class)."""
    balance = table.metadata["partition"]["mass_balance"]   # the FMU's products need it
    assert balance["to_s"] - balance["from_s"] >= 0.9 * (
        table.metadata["loop"]["end_in_run_s"] - table.metadata["loop"]["start_in_run_s"]) - 0.5
    assert balance["particles_fed"] == balance["particles_inserted_by_log"] > 0
    assert balance["particles_lost"] <= balance["particles_fed"] / 2000
    assert balance["particles_counted_twice"] == 0
    lost = 0
    for c in balance["classes"]:
        out = c["left_over_upper"] + c["left_over_lower"] + c["passed_lower"]
        lost += c["in_box_start"] + c["fed_counted"] - c["in_box_end"] - out
        assert abs(c["binomial_sigmas_of_share"]) <= 4.0, c
    assert 0 <= lost <= balance["particles_lost"]
    assert balance["particles_fed"] == pytest.approx(balance["particles_configured"], rel=0.02)
