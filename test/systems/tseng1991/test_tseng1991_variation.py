"""Detection on varied images (stripes, blur, noise, gamma, exposure, texture, pitch, occluder).

The bench (``python bench/bench_tseng1991.py detection``) develops on seed 0; these tests draw
other seeds, so they check images the pipeline was not tuned on.
"""

import numpy as np

from ilc_ros.systems.tseng1991.core import variation as V

TEST_SEED = 1017


def test_factors_are_drawn_in_their_ranges():
    """Each varied factor lies in its range; the others stay nominal."""
    rng = np.random.default_rng(TEST_SEED)
    for _ in range(50):
        v = V.draw_factors(rng, V.FACTORS)
        for f, (lo, hi) in V.RANGES.items():
            assert lo <= v[f] <= hi, (f, v[f])
    v = V.draw_factors(rng, ('blur',))
    assert v['stripe'] is None and v['noise'] == 0.0 and v['gamma'] == 1.0
    assert v['pitch'] == 0.0 and v['occlusion'] == 0.0 and 0.5 <= v['blur'] <= 1.5


def test_detection_rate_on_images_varied_in_everything_at_once():
    """All factors varied at once, unseen seeds: >= 70 % of eligible faces found, no blank."""
    r = V.detection_rates(n_images=4, seed=TEST_SEED, conditions=('all',))['all']
    assert r['eligible'] >= 6
    assert r['rate'] >= 0.7, r
    assert r['blank_with_full_face'] == 0, r


def test_occluder_hides_part_of_a_face():
    """The occluder's pixels leave the ground truth; occluded faces keep fewer points."""
    rng = np.random.default_rng([TEST_SEED, 99])
    smp = V.varied_image(rng, ('occlusion',))
    assert np.any(smp['result'].face_id == V.OCCLUDED)
    assert set(smp['fully_visible']) <= set(smp['eligible'])
