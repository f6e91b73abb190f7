"""The synthetic scenes are valid, deterministic and genuinely multimodal given the past."""

from collections import defaultdict

import numpy as np

from data_prep.synthetic import BRANCH_PROBS, generate_scene
from unitraj_awta.data.samples import SampleConfig, build_samples
from unitraj_awta.scene import PolylineType


def test_deterministic_and_valid():
    a = generate_scene(np.random.default_rng([5, 3]), 3, seed=5)
    b = generate_scene(np.random.default_rng([5, 3]), 3, seed=5)
    c = generate_scene(np.random.default_rng([5, 4]), 4, seed=5)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.scenario_id == b.scenario_id != c.scenario_id
    assert a.num_frames == 81 and a.current_index == 20
    kinds = set()
    for i in range(30):
        s = generate_scene(np.random.default_rng([0, i]), i).validate()
        kinds.add(s.meta["junction"])
        assert PolylineType.CROSSWALK in s.map_types and PolylineType.ROAD_EDGE_BOUNDARY in s.map_types
    assert kinds == {"cross", "tee", "fork"}


def test_dense_scenes_have_realistic_size():
    s = generate_scene(np.random.default_rng(0), 0, dense=True)
    assert 70 <= s.num_tracks <= 90 and 270 <= s.num_polylines <= 350


def test_same_history_many_futures():
    cfg = SampleConfig(max_agents=8, max_polylines=32, max_points=20)
    bins = defaultdict(set)
    labels = []
    for i in range(150):
        for s in build_samples(generate_scene(np.random.default_rng([0, i]), i), cfg)[0]:
            # bin the history coarsely: speed and how far the agent is from the first map feature ahead
            speed = np.hypot(*s.agent_states[0, -1, 7:9])
            curvature = s.agent_states[0, 0, 1]  # lateral offset of the oldest frame
            key = (int(speed // 2), int(curvature // 1.0))
            end = s.target[s.target_mask][-1, :2]
            bins[key].add(int(np.sign(round(float(end[1]) / 10.0))))  # left / straight / right ending
            labels.append(s.mode_label)
    multi = [k for k, v in bins.items() if len(v) >= 2]
    assert len(multi) >= 0.5 * len(bins) and len(multi) >= 5
    freq = np.bincount(labels, minlength=4) / len(labels)
    # branch frequencies are unbalanced, in the order of the generating probabilities
    assert freq[0] > freq[1] > freq[2] > 0 and freq[0] > 0.45
    assert abs(freq[0] - BRANCH_PROBS[0]) < 0.15


def test_possible_futures_hold_the_drawn_one():
    from data_prep.synthetic import SPEED_PROFILES, scene_futures

    n_alts, spread = [], []
    for i in range(25):
        scene = generate_scene(np.random.default_rng([3, i]), i, seed=3)
        futures = scene_futures(3, i)
        movers = [str(a) for a in np.flatnonzero(scene.to_predict)]
        assert sorted(futures) == sorted(movers)
        for tid, fut in futures.items():
            a = int(tid)
            J = len(fut.prob)
            assert fut.xy.shape == (J, 60, 2) and J % len(SPEED_PROFILES) == 0 and J >= 6
            assert abs(fut.prob.sum() - 1.0) < 1e-9
            valid = scene.valid[a, 21:]
            err = np.linalg.norm(fut.xy - scene.positions[a, 21:, :2], axis=-1)  # [J, 60]
            ade = (err * valid).sum(-1) / valid.sum()
            # the drawn future is one of the alternatives of its branch, up to its acceleration draw and
            # noise (an agent that stops before the junction has several branches alike)
            assert ade[fut.branch == scene.mode_label[a]].min() < 2.5
            spread.append(np.median(ade))  # the other alternatives are other futures
            n_alts.append(J)
    assert max(n_alts) == 12  # 4-way crossing: 4 branches x 3 profiles
    assert np.median(spread) > 5.0
