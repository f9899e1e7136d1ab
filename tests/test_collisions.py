"""Continuous collision detection vs brute-force sampling of the two straight moves (2.20)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_cov_env.collisions import segment_clearances, update_contacts

coords = st.floats(-5, 5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(coords, min_size=8, max_size=8), st.floats(0.01, 1.0), st.floats(0.01, 1.0))
def test_clearance_matches_dense_sampling(c, ra, rb):
    start = np.array([[c[0], c[1]], [c[2], c[3]]])
    end = np.array([[c[4], c[5]], [c[6], c[7]]])
    radii = np.array([ra, rb])
    got = segment_clearances(start, end, radii)[0, 1]
    s = np.linspace(0, 1, 20001)[:, None]
    rel = (start[1] - start[0]) + s * ((end[1] - end[0]) - (start[1] - start[0]))
    sampled = np.linalg.norm(rel, axis=1).min() - ra - rb
    step = np.linalg.norm((end[1] - end[0]) - (start[1] - start[0]))
    assert got <= sampled + 1e-12                 # exact minimum is below any sample
    assert got >= sampled - step / 20000 - 1e-12  # and within one sample spacing of it


def test_pass_through_is_a_contact_and_onsets_count_once():
    r = np.array([0.1, 0.1])
    start = np.array([[0.0, 0.0], [2.0, 0.0]])
    end = np.array([[2.0, 0.0], [0.0, 0.0]])  # swap: apart at both ends, touching mid-step
    contact = np.zeros((2, 2), dtype=bool)
    min_clear, touched, onsets, n_onsets, n_pairs = update_contacts(start, end, r, contact)
    assert touched.all() and n_onsets == 1 and n_pairs == 1 and onsets.tolist() == [1, 1]
    assert min_clear[0] == -0.2
    assert not contact.any()  # apart at the end of the step
    # staying in contact: a contact step but no new onset
    start2 = np.array([[0.0, 0.0], [0.15, 0.0]])
    contact[:] = True
    np.fill_diagonal(contact, False)
    _, touched, onsets, n_onsets, n_pairs = update_contacts(start2, start2, r, contact)
    assert touched.all() and n_onsets == 0 and n_pairs == 1


def test_exact_contact_distance_counts_as_collision():
    r = np.array([0.25, 0.25])
    x = np.array([[0.0, 0.0], [0.5, 0.0]])  # ||x_A - x_B|| = r_A + r_B: (2.20) says collision
    _, touched, *_ = update_contacts(x, x, r, np.zeros((2, 2), dtype=bool))
    assert touched.all()
