from pathlib import Path

from egodepth.pipeline import World
from egodepth.reproduce import VariantRun, report

WORLD = World(root=Path("w"), raw_root=Path("w/raw"), odometry_root=Path("w/odometry"),
              test_files=Path("t"), test_scenes=Path("s"), test_sequences=["05"],
              size=(416, 128))


def run(variant, seed, abs_rel, ate, params, train_s, steps, auc=None):
    depth = {k: abs_rel for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")}
    attention = (
        {"auc": auc, "mean_alpha_moving": 0.4, "mean_alpha_static": 0.8} if auc else None
    )
    return VariantRun(variant, seed, depth, {"05": ate}, params, train_s, steps, attention)


def test_tables_from_fixed_numbers():
    runs = [
        run("baseline", 0, 0.30, 0.020, 1000, 100.0, 100),
        run("baseline", 1, 0.20, 0.010, 1000, 100.0, 100),
        run("attention", 0, 0.10, 0.008, 950, 120.0, 100, auc=0.7),
        run("attention", 1, 0.10, 0.006, 950, 120.0, 100, auc=0.9),
    ]
    md = report(runs, WORLD).markdown()
    # mean ± population std over the two seeds
    assert "| baseline | 0.250 ± 0.050 |" in md
    assert "| attention | 0.0070 ± 0.0010 |" in md
    assert "| baseline | 1,000 | 1.000x | 100 ± 0 | 1.000 | 1.000x |" in md
    assert "| attention | 950 | 0.950x | 100 ± 0 | 1.200 | 1.200x |" in md
    assert "| attention | 0.800 ± 0.100 | 0.400 ± 0.000 | 0.800 ± 0.000 |" in md
    assert "Seq. 05" in md


def test_single_seed_has_no_std_and_html_has_the_tables():
    doc = report([run("bf", 0, 0.123, 0.0042, 10, 5.0, 10)], WORLD)
    assert "| bf | 0.123 | 0.123 |" in doc.markdown()
    assert "| bf | 0.0042 |" in doc.markdown()
    html = doc.html()
    assert "<td>bf</td><td>0.123</td>" in html and "<th>Variant</th>" in html
