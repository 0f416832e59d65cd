"""Carroll et al. 2019's published results (``../shared/reference/published_results.md``, from the authors'
result files): mean sparse return per 400-step game (2019 rules) and its standard error, per layout.

``idx0`` / ``idx1``: the first-named agent plays seat 0 / seat 1. Keys are jaxcook's canonical layout names.
``tests/test_human_proxy.py`` checks these against the reference file.
"""

LAYOUT_ORDER = ("cramped_room", "asymmetric_advantages", "coordination_ring", "forced_coordination",
                "counter_circuit")

#: pairing -> (mean, se) per layout, in LAYOUT_ORDER
PUBLISHED_2019: dict[str, tuple[tuple[float, float], ...]] = {
    "SP+SP": ((198.8, 4.1), (167.2, 3.6), (190.8, 4.2), (151.9, 3.3), (122.3, 3.8)),
    "PPO_SP+H_proxy idx0": ((96.8, 5.3), (37.5, 4.6), (66.9, 11.1), (23.2, 2.7), (31.0, 1.6)),
    "PPO_SP+H_proxy idx1": ((111.2, 3.0), (103.2, 3.0), (72.8, 10.3), (37.9, 7.4), (32.0, 3.3)),
    "PPO_BC+H_proxy idx0": ((156.4, 1.5), (72.6, 19.4), (126.4, 3.2), (58.9, 3.0), (69.5, 2.2)),
    "PPO_BC+H_proxy idx1": ((163.9, 1.6), (178.8, 2.7), (129.8, 3.6), (76.9, 2.3), (57.6, 2.5)),
    "BC+H_proxy idx0": ((103.5, 3.4), (136.5, 7.0), (59.0, 5.4), (20.5, 4.3), (38.0, 4.0)),
    "BC+H_proxy idx1": ((110.0, 3.4), (137.5, 8.4), (70.0, 4.0), (31.0, 5.0), (44.0, 3.0)),
    "BC_train+BC_train": ((109.5, 2.4), (136.0, 5.3), (67.0, 5.1), (25.5, 4.4), (48.0, 3.2)),
    "H_proxy+H_proxy": ((115.0, 3.3), (140.5, 7.5), (67.0, 4.7), (30.0, 4.3), (47.5, 2.1)),
}


def published(pairing: str, layout: str) -> tuple[float, float]:
    return PUBLISHED_2019[pairing][LAYOUT_ORDER.index(layout)]
