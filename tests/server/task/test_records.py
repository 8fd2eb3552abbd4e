"""One record per concept: the checks and the IRM counts the API serves are the library's
own pydantic records, so a field the library adds reaches the API (and the run log), and
nothing on the way drops what it does not know."""

import inspect

import pytest
from pydantic import BaseModel, Field, ValidationError

from manway.perception.camcheck import CameraCheck
from manway.perception.floorcheck import FloorCheck
from manway.perception.gate import GateInput, GateResult, judge
from manway.perception.wallfit import AsBuilt, Score
from manway.planning.irm import IrmStats
from manway.server.api import schemas
from manway.server.api.main import create_app
from manway.server.task import models
from tests.server.conftest import settings

# where each library record sits in the API's result models
PLACES = [
    (models.PerceiveResult, "camera_check", CameraCheck),
    (models.PerceptionChecks, "floor", FloorCheck),
    (models.PerceptionChecks, "gate", GateResult),
    (models.PerceptionChecks, "as_built", AsBuilt),
    (models.PlanBaseResult, "stats", IrmStats),
    (models.IrmOut, "stats", IrmStats),
]


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return create_app(settings(tmp_path_factory.mktemp("records"))).openapi()


@pytest.mark.parametrize(("model", "field", "record"), PLACES, ids=lambda x: getattr(x, "__name__", x))
def test_the_api_holds_the_library_record_itself(model, field, record):
    ann = model.model_fields[field].annotation
    assert ann is record or record in getattr(ann, "__args__", ()), ann


@pytest.mark.parametrize("record", [CameraCheck, FloorCheck, GateResult, AsBuilt, IrmStats], ids=lambda r: r.__name__)
def test_the_served_schema_is_generated_from_the_library_record(spec, record):
    served = spec["components"]["schemas"][record.__name__]
    fields = set(record.model_fields) | set(record.model_computed_fields)
    assert set(served["properties"]) == fields
    for name, f in record.model_fields.items():  # the library's descriptions are the API's
        if f.description:
            assert served["properties"][name]["description"] == f.description


def _gate() -> GateResult:
    return judge(GateInput(floor_verified=True, floor_consistent=True, camera_checked=True, noise_factor=1.0,
                           fitness=0.9, rmse_m=0.01, wall_distance_m=1.3, fx_px=674.6, agreement=0.99,
                           agree_points=4000, rim_seen=0.9, model="design", determined=True))


def test_a_field_added_in_the_library_reaches_the_api_record():
    class GateWithMore(GateResult):  # the library's record, one field later
        glare_share: float = Field(description="share of the view washed out")

    g = GateWithMore(**_gate().model_dump(), glare_share=0.25)
    assert "glare_share" in GateWithMore.model_json_schema(mode="serialization")["properties"]
    assert g.model_dump()["glare_share"] == 0.25


def test_a_record_from_another_version_is_refused_not_trimmed():
    """Where a record arrives as data (a check's dict from the perception session) a field
    the API's record does not know is an error, never silently dropped."""
    floor = FloorCheck(verified=False, consistent=False, bias_m=0.0, scale=0.0, tilt_deg=0.0, tilt_axis_c=(0, 0, 1),
                       se=(0, 0, 0), noise_factor=1.0, n_points=0, reason="too_little_floor")
    wall = AsBuilt(model="design", manway_y_m=0.0, manway_z_m=1.15, manway_diameter_m=0.45, half_width_m=0.9,
                   height_m=1.9, seen={"y": True}, y_spread_m=0.001, score=Score.of(100, 90, 2, 8))
    checks = {"source": "network", "gate": _gate().model_dump(), "as_built": wall.model_dump(),
              "floor": floor.model_dump()}
    typed = models.PerceptionChecks.model_validate(checks)
    assert typed.model_dump() == checks  # every field of every record, as the library wrote it
    assert typed.as_built.occluded_share == 0.08
    with pytest.raises(ValidationError, match="glare_share"):
        models.PerceptionChecks.model_validate({**checks, "gate": {**checks["gate"], "glare_share": 0.25}})
    with pytest.raises(ValidationError, match="glare_share"):
        CameraCheck.model_validate({"glare_share": 0.25})


def _models(module) -> list[type[BaseModel]]:
    return [v for v in vars(module).values() if inspect.isclass(v) and issubclass(v, BaseModel)]


def test_no_api_model_ignores_unknown_fields():
    ignoring = [m.__name__ for m in _models(models) + _models(schemas) if m.model_config.get("extra") == "ignore"]
    assert ignoring == []


def test_derived_fields_are_recomputed_when_a_dump_is_read_back():
    import numpy as np

    delta = np.eye(4)
    delta[:3, 3] = (0.003, 0.004, 0.0)  # 5 mm off
    chk = CameraCheck(verified=True, correctable=True, reason="ok", scale=0.001, bias_m=0.002, se=(0.01, 0.001, 0, 0),
                      noise_factor=1.1, rms_m=0.002, n_points=900, delta=delta)
    d = chk.model_dump()
    assert d["translation_m"] == pytest.approx(0.005) and d["rotation_deg"] == 0.0
    back = CameraCheck.model_validate({**d, "translation_m": 99.0})  # a derived value is not read back
    assert back.translation_m == pytest.approx(0.005) and np.array_equal(back.matrix, delta)


def test_a_try_rejected_at_verification_keeps_its_verification_time_in_the_record():
    # as planning.passage_motion.plan_passage_motion writes a try whose path failed verification
    t = {"method": "policy", "ok": False, "reason": "verification: within 10 mm", "planning_s": 0.02,
         "verify_s": 0.015}
    assert models.FallbackTry(**t).verify_s == 0.015
    assert models.FallbackTry(method="final_approach", ok=False, planning_s=0.0).verify_s is None
    with pytest.raises(ValidationError):
        models.FallbackTry(**t, verify_ms=15.0)
