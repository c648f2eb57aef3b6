"""Config trees check their ranges after overrides (core/config_tree.py: with_overrides -> check_tree) and
describe themselves with their field docs."""
from __future__ import annotations

import re

import pytest
import yaml

from hybrid_tio.core.config_tree import describe, to_dict, with_overrides
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.factors.baseline_config import StrapdownConfig, VioConfig, WheelImuConfig, ZuptConfig
from hybrid_tio.factors.graph_config import GraphConfig, graph_config_from_params

TREES = [GraphConfig, StrapdownConfig, ZuptConfig, WheelImuConfig, VioConfig]


@pytest.mark.parametrize("tree", TREES)
def test_defaults_pass_and_describe_round_trips(tree):
    cfg = with_overrides(tree(), {})
    assert yaml.safe_load(describe(cfg)) == to_dict(cfg)


@pytest.mark.parametrize("key, value", [
    ("smoother.lag_s", "-1"), ("relpose.robust_k", "0"), ("relpose.chi2_gate", "0"), ("imu.gap_factor", "1"),
    ("prior.gyro_bias_sigma", ".nan"), ("smoother.lag_margin_s", "5.0"), ("smoother.relinearize_skip", "0"),
    ("standstill.min_fraction", "1.5"), ("nuc.stride", "0"), ("time_offset.coarse_step_s", "3.0"),
    ("relpose.gate_max_consecutive", "-1"), ("time_offset.value_s", ".inf"),
    ("foot.displacement_huber_k", "0"),
])
def test_graph_override_out_of_range_names_the_field(key, value):
    with pytest.raises(ConfigError, match="^" + re.escape(f"graph params.{key} = ")):
        graph_config_from_params({key: value})


def test_in_range_edges_are_accepted():
    cfg = graph_config_from_params({"relpose.chi2_gate": "null", "relpose.gate_holdoff_s": 0,
                                    "standstill.min_fraction": 1,
                                    "relpose.gate_max_consecutive": 0, "smoother.lag_margin_s": 0,
                                    "foot.displacement_huber_k": "null"})
    assert cfg.relpose.chi2_gate is None and cfg.standstill.min_fraction == 1.0
    assert cfg.foot.displacement_huber_k is None


@pytest.mark.parametrize("tree, key, value", [
    (StrapdownConfig, "output_rate_hz", 0), (StrapdownConfig, "init.search_s", 0.1), (ZuptConfig, "ekf.zupt_sigma", 0),
    (WheelImuConfig, "init_sigma_gyro_bias", -1e-3), (VioConfig, "frontend.quality_level", 2.0),
    (VioConfig, "min_track_keyframes", 1), (VioConfig, "standstill.vel_sigma_mps", 0), (VioConfig, "horizon_s", 0.3),
])
def test_baseline_override_out_of_range_names_the_dotted_field(tree, key, value):
    with pytest.raises(ConfigError, match="^" + re.escape(f"params.{key} = ")):
        with_overrides(tree(), {key: value})
