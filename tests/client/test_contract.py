"""The client and the server agree: its models are the served schema's (generated from it,
field for field), and its route table is the served one, both ways."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest
from pydantic import BaseModel, TypeAdapter

from manway.client import AsyncClient, Client, codegen, models
from manway.client.errors import KINDS
from manway.client.routes import ROUTES

REF = "#/components/schemas/{model}"
MODELS = Path(models.__file__)


def _strip(schema):
    """A schema without what does not change what validates: titles, descriptions, defaults,
    ``readOnly`` (a value the server computes is an ordinary field of its answer) and
    ``additionalProperties: false`` (the client's answers ignore unknown fields)."""
    if isinstance(schema, dict):
        return {k: _strip(v) for k, v in schema.items()
                if k not in ("title", "description", "default", "readOnly")
                and not (k == "additionalProperties" and v is False)}
    if isinstance(schema, list):
        return [_strip(v) for v in schema]
    return schema


def _schema_of(tp) -> dict:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return {"$ref": REF.format(model=tp.__name__)}
    js = TypeAdapter(tp).json_schema(ref_template=REF)
    js.pop("$defs", None)
    return _strip(js)


def test_the_models_module_is_what_the_served_schema_generates(openapi):
    # regenerate with: python -m manway.client.codegen URL/openapi.json manway/client/models.py
    assert codegen.render(openapi) == MODELS.read_text(), "manway/client/models.py is stale: regenerate it"


def test_every_component_validates_as_the_server_declares(openapi):
    components = openapi["components"]["schemas"]
    assert sorted(components) == sorted(n for n in components if hasattr(models, n))
    for name, served in components.items():
        ours = getattr(models, name)
        js = ours.model_json_schema(ref_template=REF) if isinstance(ours, type) and issubclass(ours, BaseModel) \
            else TypeAdapter(ours).json_schema(ref_template=REF)
        js.pop("$defs", None)
        assert _strip(js) == _strip(served), name


def test_request_models_refuse_unknown_fields_and_answers_ignore_them():
    with pytest.raises(ValueError, match="extra"):
        models.JointMove(q=[0.0] * 6, sped=0.5)
    assert models.Health.model_validate({"status": "ok", "sim_running": True, "task_state": "IDLE",
                                         "alarms": [], "added_later": 1}).task_state is models.TaskState.IDLE


def _operations(openapi) -> dict[tuple[str, str], dict]:
    return {(method.upper(), path): op for path, ops in openapi["paths"].items() for method, op in ops.items()}


def test_every_served_route_is_a_client_route_and_back(openapi):
    served = set(_operations(openapi))
    ours = {(r.method, r.path) for r in ROUTES.values()}
    assert len(ours) == len(ROUTES)  # no route twice
    assert served - ours == set(), "served but not in the client"
    assert ours - served == set(), "in the client but not served"


@pytest.mark.parametrize("name", sorted(ROUTES))
def test_each_route_sends_and_answers_what_its_operation_declares(openapi, name):
    r = ROUTES[name]
    op = _operations(openapi)[(r.method, r.path)]
    params = {(p["in"], p["name"]): p.get("required", False) for p in op.get("parameters", [])}
    assert {n for (where, n) in params if where == "query"} == set(r.query)
    assert {n for (where, n) in params if where == "path"} == {f.split("}")[0] for f in r.path.split("{")[1:]}
    key = params.get(("header", "Idempotency-Key"))
    assert r.key == ("none" if key is None else "required" if key else "optional")
    body = op.get("requestBody")
    if r.body is None:
        assert body is None
    else:
        schema = body["content"]["application/json"]["schema"]
        refs = [schema] if "$ref" in schema else [s for s in schema["anyOf"] if "$ref" in s]
        assert [s["$ref"].rsplit("/", 1)[1] for s in refs] == [r.body.__name__]
        assert bool(body.get("required")) is r.body_required
    (media, content), = op["responses"]["200"]["content"].items()
    assert media == r.media
    if r.media == "application/json":
        assert _schema_of(r.response) == _strip(content["schema"])
    else:
        assert r.response is bytes and content["schema"] == {"type": "string", "format": "binary"}


def test_every_error_kind_the_server_declares_has_its_exception(openapi):
    kinds = openapi["components"]["schemas"]["ErrorOut"]["properties"]["error"]["enum"]
    assert sorted(kinds) == sorted(KINDS)


@pytest.mark.parametrize("name", sorted(ROUTES))
def test_sync_and_async_clients_offer_each_route_with_one_signature(name):
    sync, aio = getattr(Client, name), getattr(AsyncClient, name)
    assert inspect.iscoroutinefunction(aio) and not inspect.iscoroutinefunction(sync)
    assert inspect.signature(sync) == inspect.signature(aio)
    assert f'call("{name}"' in inspect.getsource(sync) and f'call("{name}"' in inspect.getsource(aio)
