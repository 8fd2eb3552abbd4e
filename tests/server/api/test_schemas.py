"""The OpenAPI schema types every response: a client never finds a result's keys by trial."""

import pytest

from manway.server.api.main import create_app
from tests.server.conftest import settings

# raw JSON on purpose: the run log's rows and commands as they were logged
# free JSON by design: a log row's payload, and the values behind an alarm (they differ by its condition)
RAW_JSON = {("LogRowOut", "payload"), ("CommandRow", "payload"), ("AlarmOut", "data")}


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return create_app(settings(tmp_path_factory.mktemp("schema"))).openapi()


def _untyped(schema: dict, where: str, schemas: dict, seen: set) -> list[str]:
    """Every place under ``schema`` that says nothing about its value."""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[1]
        if name in seen:
            return []
        seen.add(name)
        return _untyped(schemas[name], name, schemas, seen)
    bad = []
    if not ({"type", "anyOf", "oneOf", "allOf", "const", "enum"} & set(schema)):
        bad.append(where)
    if schema.get("type") == "object" and "properties" not in schema and not isinstance(
            schema.get("additionalProperties"), dict):
        bad.append(where)
    for key in ("anyOf", "oneOf", "allOf", "prefixItems"):
        for k, sub in enumerate(schema.get(key, [])):
            bad += _untyped(sub, f"{where}.{key}[{k}]", schemas, seen)
    if isinstance(schema.get("items"), dict):
        bad += _untyped(schema["items"], f"{where}[]", schemas, seen)
    if isinstance(schema.get("additionalProperties"), dict):
        bad += _untyped(schema["additionalProperties"], f"{where}{{}}", schemas, seen)
    for name, sub in schema.get("properties", {}).items():
        if (where, name) in RAW_JSON:
            continue
        bad += _untyped(sub, f"{where}.{name}", schemas, seen)
    return bad


def test_every_response_of_every_route_is_typed(spec):
    schemas = spec["components"]["schemas"]
    bad, seen = [], set()
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            ok = [code for code in op["responses"] if code.startswith("2")]
            assert ok, f"{method} {path} documents no success response"
            for code, resp in op["responses"].items():
                content = resp.get("content")
                assert content, f"{method} {path} {code} has no content schema"
                for media, body in content.items():
                    if media.startswith("image/"):
                        assert body["schema"] == {"type": "string", "format": "binary"}, (path, media)
                        continue
                    bad += _untyped(body["schema"], f"{method} {path} {code}", schemas, seen)
    assert not bad, bad


def test_every_error_status_answers_the_one_error_model(spec):
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            for code, resp in op["responses"].items():
                if code[0] in "45":
                    ref = resp["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/ErrorOut"), (method, path, code, ref)
            if method == "post":
                assert {"401", "422"} <= set(op["responses"]), (path, sorted(op["responses"]))


def test_every_route_is_described(spec):
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            assert len(op.get("description", "")) > 20, f"{method} {path} has no description"


def test_phase_results_are_in_the_schema_with_units_and_frames(spec):
    schemas = spec["components"]["schemas"]
    results = schemas["TaskStatus"]["properties"]["results"]["additionalProperties"]
    assert results["discriminator"]["propertyName"] == "phase"
    assert set(results["discriminator"]["mapping"]) == {"PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT",
                                                       "ATTACH", "RETRACT",  # the installation
                                                       "REACH", "DETACH", "EXTRACT", "PLACE"}  # the removal
    assert set(schemas["PlanarPose"]["required"]) == {"frame", "x_m", "y_m", "yaw_deg"}
    assert set(schemas["Pose"]["required"]) == {"frame", "position_m", "quat_wxyz"}
    assert schemas["Frame"]["enum"] == ["world", "compartment"]
    for name in ("PerceiveResult", "PlanBaseResult", "NavigateResult", "PickResult", "InsertResult",
                 "AttachResult", "RetractResult"):
        for field, prop in schemas[name]["properties"].items():
            unit = field.endswith(("_m", "_s", "_deg", "_rad", "_pct", "_ms", "_w", "_c")) or "[" in prop.get(
                "description", "")
            typed = ("$ref" in prop or "allOf" in prop or any("$ref" in a for a in prop.get("anyOf", []))
                     or "$ref" in prop.get("items", {}))
            plain = prop.get("type") in ("boolean", "string") or "enum" in prop or "const" in prop
            assert unit or typed or plain or field in ("frames", "fused_frames", "corrections", "contacts",
                                                       "rejected", "views", "log", "feasibility", "robust_feasibility",
                                                       "fitness",
                                                       "method", "phase", "policy", "points"), (name, field)


def test_operation_ids_are_the_route_functions_and_unique(spec):
    ids = [op["operationId"] for ops in spec["paths"].values() for op in ops.values()]
    assert len(ids) == len(set(ids)) and "post_compute" in ids and "get_state" in ids
