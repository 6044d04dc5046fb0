"""Channel schemas: self-contained JSON Schemas that the recorded JSON satisfies."""

from __future__ import annotations

import json

import jsonschema
import msgspec
import pytest

from common import codec
from common.messages import (
    MESSAGE_TYPES,
    Header,
    Injection,
    JointState,
    MoveObject,
    ObservedState,
    Pose,
    Quat,
    SetEStop,
    Vec3,
)
from common.recording.schema import JSON_SCHEMA_DIALECT, json_schema, json_schema_bytes

HEADER = Header(robot="sim", seq=3, stamp_ns=2_000_000)


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_every_message_type_has_an_object_schema_at_the_root(name):
    schema = json_schema(MESSAGE_TYPES[name])
    assert schema["type"] == "object"
    assert schema["$schema"] == JSON_SCHEMA_DIALECT
    assert "$ref" not in schema
    jsonschema.Draft202012Validator.check_schema(schema)


@pytest.mark.parametrize(
    "msg",
    [
        ObservedState(
            header=HEADER,
            joints=JointState(names=["j1"], positions=[0.5]),
            objects={"cup": Pose(position=Vec3(0.3, 0.1, 0.0), orientation=Quat(0.0, 1.0, 0.0, 0.0))},
        ),
        Injection(header=HEADER, request_id="r1", fault=SetEStop(pressed=True)),
        Injection(header=HEADER, request_id="r2", fault=MoveObject(object="cup", delta=Vec3(0.1))),
    ],
    ids=["observed", "estop", "move"],
)
def test_recorded_json_validates_against_its_schema(msg):
    schema = json.loads(json_schema_bytes(type(msg)))
    jsonschema.validate(json.loads(codec.encode_json(msg)), schema)


def test_schema_refuses_json_that_breaks_the_contract():
    schema = json_schema(ObservedState)
    bad = json.loads(codec.encode_json(ObservedState(header=HEADER)))
    bad["header"]["seq"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_raises_if_type_is_not_an_object_struct():
    with pytest.raises(TypeError, match="Vec3 is not a Struct encoded as a JSON object"):
        json_schema(Vec3)


def test_schema_bytes_are_the_schema_as_json():
    assert msgspec.json.decode(json_schema_bytes(Injection)) == json_schema(Injection)
