"""Model files written before F had a noise term and a length scale per parameter still load
and predict exactly what they predicted then (the files and their predictions were written by
that version of execmodel, in tests/legacy_models/)."""

import json
from pathlib import Path

import numpy as np
import pytest
from execmodel.formats.model_file import read_model

LEGACY = Path(__file__).parent / "legacy_models"


@pytest.mark.parametrize("name", ["exact_v1", "sparse_v2"])
def test_a_legacy_model_predicts_as_it_did(name):
    expected = json.loads((LEGACY / "predictions.json").read_text())
    points = np.array(expected["points"])
    f = read_model(LEGACY / f"{name}.json").model.success_model
    assert f.predict(points).tolist() == expected[name]["mean"]
    np.testing.assert_allclose(f.predict_std(points), expected[name]["std"], rtol=1e-9, atol=1e-12)
