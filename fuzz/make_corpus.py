#!/usr/bin/python3
"""Writes the fuzz targets' seed corpora (fuzz/corpus/<target>/), deterministically:

  /usr/bin/python3 fuzz/make_corpus.py

  fuzz_http        one raw HTTP/1.1 request per endpoint and method of server/openapi.json
                   (its examples where it has them; else the schema's enums, minimums and the
                   shipped experiment for Experiment bodies), a pipelined sequence, and the
                   known-bad requests listed in KNOWN_BAD_HTTP
  fuzz_experiment  experiments/*.json and a 10 000-deep nesting
  fuzz_health      shipped scenarios (experiment inline), health settings, stored summaries
  fuzz_ws_message  subscribe messages and the known-bad ones in WS_MESSAGES
  fuzz_foxglove    Foxglove protocol client messages (text: b"t" + JSON, binary: b"b" + frame)
                   and known-bad ones, FOXGLOVE_MESSAGES

The generated files are committed; rerun after openapi.json or the experiments change (the
script first removes the files it wrote before, named *.seed, and leaves other files alone).
"""
import json
import os
import re
import struct
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "fuzz", "corpus")
HOST = "127.0.0.1:8080"


def request(method, target, body=None, headers=(), version="HTTP/1.1"):
    """A raw request as the server reads it (bytes; CRLF line ends)."""
    lines = [f"{method} {target} {version}".encode(), f"Host: {HOST}".encode()]
    for h in headers:
        lines.append(h if isinstance(h, bytes) else h.encode())
    if body is not None:
        if isinstance(body, str):
            body = body.encode()
        if not any((h if isinstance(h, str) else h.decode("latin-1")).lower().startswith("content-type:") for h in headers):
            lines.append(b"Content-Type: application/json")
        lines.append(f"Content-Length: {len(body)}".encode())
    return b"\r\n".join(lines) + b"\r\n\r\n" + (body or b"")


def slug(text):
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").lower() or "root"


def experiment(name="swing_diarc_ls.json", duration_s=2.0):
    """A shipped experiment, shortened (each one a POST starts is a run of the fuzzed Service)."""
    with open(os.path.join(ROOT, "experiments", name)) as f:
        e = json.load(f)
    e["duration_s"] = duration_s
    e["events"] = [ev for ev in e.get("events", []) if ev["t_s"] <= duration_s]
    return e


def compact(j):
    return json.dumps(j, separators=(",", ":"))


def example_of(obj):
    """An OpenAPI example (example / examples) if the object has one."""
    if "example" in obj:
        return [obj["example"]]
    if "examples" in obj:
        ex = obj["examples"]
        return [v.get("value", v) if isinstance(v, dict) else v for v in (ex.values() if isinstance(ex, dict) else ex)]
    return []


def param_values(p):
    """Values for one parameter: its examples, else its enum, else its minimum (or 1)."""
    vals = example_of(p) + example_of(p.get("schema", {}))
    if vals:
        return vals
    s = p.get("schema", {})
    if "enum" in s:
        return s["enum"]
    if s.get("type") == "integer":
        return [s.get("minimum", 1)]
    if s.get("type") == "string":
        return ["diarc"] if p["name"] == "controller" else (["ls"] if p["name"] == "estimator" else ["x"])
    return ["1"]


# Bodies for request bodies whose schema has no example (the README's and server/README.md's).
EXTRA_BODIES = {
    ("/api/rig", "patch"): [{"payload_kg": 10}, {"estimator": "gradient"}, {"target_realtime_factor": 2},
                            {"faults": {"friction_factor": 1.5}}, {"controller": "darc"},
                            {"trajectory": experiment()["trajectory"]}],
    ("/api/sweeps", "post"): [{"spec": {"name": "fuzz", "base": experiment(duration_s=0.5),
                                        "axes": [{"field": "seed", "values": [1, 2]}]}}],
}


def bodies(path, method, op):
    rb = op.get("requestBody")
    if not rb:
        return [None]
    media = rb.get("content", {}).get("application/json", {})
    out = [compact(v) for v in example_of(media) + example_of(media.get("schema", {}))]
    schema = media.get("schema", {})
    refs = json.dumps(schema)
    if not out and "#/components/schemas/Experiment" in refs:
        if "oneOf" in schema:  # {"experiment": {...}} or {"experiments": [...]}
            for alt in schema["oneOf"]:
                for key, prop in alt.get("properties", {}).items():
                    if prop.get("type") == "array":
                        out.append(compact({key: [experiment(), experiment("swing_darc.json")]}))
                    else:
                        out.append(compact({key: experiment()}))
        else:
            out.append(compact(experiment()))
    out += [compact(b) for b in EXTRA_BODIES.get((path, method), [])]
    if not out:
        out.append("{}")
    if not rb.get("required", False):
        out.append(None)
    return out


def http_seeds(api):
    seeds = {}
    for path, item in api["paths"].items():
        common = item.get("parameters", [])
        for method, op in item.items():
            if method == "parameters":
                continue
            params = common + op.get("parameters", [])
            target = path
            for p in params:
                if p["in"] == "path":
                    target = target.replace("{" + p["name"] + "}", str(param_values(p)[0]))
            queries = [p for p in params if p["in"] == "query"]
            variants = [target]
            if queries:  # every parameter at once, then each value of each parameter alone
                variants.append(target + "?" + "&".join(f"{p['name']}={param_values(p)[0]}" for p in queries))
                for p in queries:
                    for v in param_values(p):
                        variants.append(f"{target}?{p['name']}={v}")
            secured = op.get("security", api.get("security", []))
            bearer = any("bearer" in s for s in secured) and method != "get"
            for t in dict.fromkeys(variants):
                for i, body in enumerate(bodies(path, method, op)):
                    name = f"{method}_{slug(t)}" + (f"_{i}" if i else "")
                    seeds[name] = request(method.upper(), t, body)
                    if bearer and i == 0:
                        seeds[name + "_bearer"] = request(method.upper(), t, body, ["Authorization: Bearer secret"])
    # A keep-alive sequence in one input (serve_bytes answers each).
    seeds["pipelined_health_patch_rig"] = (request("GET", "/api/health") +
                                           request("PATCH", "/api/rig", compact({"payload_kg": 10})) +
                                           request("GET", "/api/rig") +
                                           request("GET", "/api/runs?limit=1", headers=["Connection: close"]))
    seeds["get_static_index"] = request("GET", "/")
    seeds["get_static_js"] = request("GET", "/js/main.js")
    return seeds


KNOWN_BAD_HTTP = {
    "bad_run_id_pct_ff": request("GET", "/api/runs/%ff"),
    "bad_static_pct_ff": request("GET", "/%ff"),
    "bad_query_status_pct_ff": request("GET", "/api/runs?status=%ff"),
    "bad_run_id_pct_minus_1": request("GET", "/api/runs/%-1"),
    "bad_patch_rig_ff_in_string": request("PATCH", "/api/rig", b'{"name": "\xff"}'),
    "bad_patch_rig_many_errors": request("PATCH", "/api/rig", b'{"payload_kg": -5, "gains": {"k3_1_s": [1, -2, 3], "x": 1}, '
                                         b'"trajectory": {"move_time_s": 0, "joints": []}, "target_realtime_factor": -1}',
                                         headers=["Content-Type: application/json"]),
    "bad_samples_unknown_column": request("GET", "/api/runs/1/samples?columns=t_s,%ff,,nope"),
    "bad_target_query_only": request("GET", "?x"),
    "bad_static_etc_passwd": request("GET", "//etc/passwd"),
    "bad_patch_rig_nested_10000": request("PATCH", "/api/rig", "[" * 10000 + "]" * 10000),
    "bad_content_length_abc": request("POST", "/api/runs", headers=["Content-Type: application/json",
                                                                    "Content-Length: abc"]) + b"{}",
    "bad_url_16k": request("GET", "/api/runs?x=" + "a" * (16 * 1024)),
    "bad_headers_9k": request("GET", "/api/health", headers=[f"X-Pad-{i:03d}: " + "p" * 100 for i in range(84)]),
    "bad_transfer_encoding_gzip": request("POST", "/api/runs", headers=["Content-Type: application/json",
                                                                        "Transfer-Encoding: gzip"]) + b"{}",
    "head_health": request("HEAD", "/api/health"),
    "bad_authorization_twice": request("POST", "/api/runs/1/stop", headers=["authorization: bearer x",
                                                                            "authorization: bearer x"]),
}


def experiment_seeds():
    seeds = {}
    exp_dir = os.path.join(ROOT, "experiments")
    for name in sorted(os.listdir(exp_dir)):
        if name.endswith(".json"):
            with open(os.path.join(exp_dir, name), "rb") as f:
                seeds["shipped_" + slug(name[:-5])] = f.read()
    seeds["bad_nested_10000"] = b"[" * 10000 + b"]" * 10000
    # Timed events of every kind of live change (run/README.md), merged onto the running values.
    e = experiment(duration_s=3.0)
    e["events"] = [
        {"t_s": 0.0, "faults": {"bulk_modulus_factor": 0.5}},
        {"t_s": 0.5, "payload_kg": 12.5, "gains": {"k1_1_s": [40, 30, 30]}},
        {"t_s": 1.0, "trajectory": {"move_time_s": 1.5}, "baseline_gains": {"kp_1_m": [200, 100, 100]}},
        {"t_s": 1.5, "estimator": "gradient"},
        {"t_s": 2.0, "controller": "darc"},
        {"t_s": 2.5, "controller": "baseline"},
    ]
    seeds["events_of_every_kind"] = compact(e).encode()
    return seeds


def sweep_seeds():
    """Sweep specs (sweep/spec.hpp) over the shipped experiment: grid, random, mixed, and bad ones."""
    base = experiment(duration_s=1.0)
    grid = {"name": "grid", "base": base, "axes": [
        {"field": "payload_kg", "values": [10.0, 20.0]}, {"field": "estimator", "values": ["ls", "gradient"]}]}
    rand = {"name": "random", "base": base, "members": 6, "seed": 7, "keep": {"mode": "decimated", "every": 10}, "axes": [
        {"field": "payload_kg", "random": {"distribution": "uniform", "min": 5, "max": 25}},
        {"field": "seed", "random": {"distribution": "integer", "min": 1, "max": 1000}},
        {"field": "sensor_noise", "random": {"distribution": "choice", "values": [True, False]}}]}
    mixed = {"name": "mixed", "base": base, "members": 4, "axes": [
        {"field": "trajectory.joints[0].amplitude_rad", "values": [0.2, 0.4]},
        {"field": "gains.k1_1_s[0]", "random": {"distribution": "log_uniform", "min": 10, "max": 100}}]}
    seeds = {"grid": grid, "random": rand, "mixed": mixed,
             "bad_unknown_field": {**grid, "axes": [{"field": "no_such_field", "values": [1]}]},
             "bad_base_path": {**grid, "base": "swing_diarc_ls.json"},
             "bad_members_not_a_multiple": {**mixed, "members": 3}}
    return {k: compact(v).encode() for k, v in seeds.items()}


def health_seeds():
    """fuzz_health: first byte 0 = a scenario (experiment inline), 1 = health settings / stored summary."""
    seeds = {}
    with open(os.path.join(ROOT, "experiments", "health_check.json")) as f:
        hc = json.load(f)
    sdir = os.path.join(ROOT, "experiments", "health")
    for name in sorted(os.listdir(sdir)):
        if name.endswith(".json") and name.startswith(("healthy", "friction_cyl2_linear_4", "leakage_step", "bulk_modulus_cyl1_linear_3")):
            with open(os.path.join(sdir, name)) as f:
                sc = json.load(f)
            sc["experiment"] = hc
            seeds["scenario_" + slug(name[:-5])] = b"\x00" + compact(sc).encode()
    seeds["scenario_path"] = b"\x00" + b'{"name":"x","experiment":"../health_check.json","runs":3,"first_seed":1}'
    seeds["settings"] = b"\x01" + compact({"baseline": {"health_check@10kg#12345678": [1, 2, 3, 4, 5]},
                                              "thresholds": {"cylinder_2.internal_leakage": 1e-12, "payload_calibration.payload_offset": 0.5}}).encode()
    cyl = [{"bulk_modulus_pa": 4e8, "bulk_modulus_sigma_pa": 1e5, "bulk_modulus_true_pa": 4e8, "internal_leakage_m3_s_pa": 2e-13,
            "internal_leakage_sigma_m3_s_pa": 1e-15, "internal_leakage_true_m3_s_pa": 2e-13}] * 3
    summary = {"name": "health_check", "payload_kg": 10.0, "status": "completed", "sim_time_s": 32.0,
               "payload_estimate_kg": 10.01, "payload_true_kg": 10.0, "friction_estimate_n_s_m": [900, 890, 920],
               "friction_true_n_s_m": [1000, 1000, 1000], "coulomb_estimate_n": [160, 160, 158], "coulomb_true_n": [150, 150, 150],
               "rms_error_mm": [0.7, 1.1, 1.3], "disturbance_estimate_nm": [0.1, 2.0, 1.0], "live_changes": [],
               "controller_history": [{"t_s": 0, "controller": "diarc"}], "estimator_history": [{"t_s": 0, "estimator": "ls"}],
               "health": {"payload_declared_kg": 10.0, "cylinders": cyl}}
    seeds["summary"] = b"\x01" + compact(summary).encode()
    seeds["summary_nulls"] = b"\x01" + compact(dict(summary, health={"payload_declared_kg": None, "cylinders": [None, 3, {}]},
                                                      friction_estimate_n_s_m=None)).encode()
    return seeds


WS_MESSAGES = {
    "subscribe": b'{"type":"subscribe","rate_hz":10,"every":5}',
    "subscribe_rate_only": b'{"type":"subscribe","rate_hz":200}',
    "subscribe_every_only": b'{"type":"subscribe","every":1000}',
    "subscribe_empty": b'{"type":"subscribe"}',
    "bad_every_1e20": b'{"type":"subscribe","every":1e20}',
    "bad_rate_minus_1e308": b'{"type":"subscribe","rate_hz":-1e308}',
    "bad_every_string": b'{"type":"subscribe","every":"5"}',
    "bad_array": b"[]",
    "bad_null": b"null",
    "bad_utf8": b'{"type":"subscribe","rate_hz":10,"\xff\xfe":1}',
    "bad_utf8_raw": b"\xff\xfe\xc3\x28",
    "bad_nested_5000": b"[" * 5000 + b"]" * 5000,
}


def service_call(service_id, call_id, encoding, data):
    """A Foxglove service call request: 0x02 | u32 service | u32 call | u32 len | encoding | data."""
    enc = encoding.encode()
    return bytes([2]) + struct.pack("<III", service_id, call_id, len(enc)) + enc + data


FOXGLOVE_MESSAGES = {
    "subscribe": b't{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":1}]}',
    "unsubscribe": b't{"op":"unsubscribe","subscriptionIds":[0]}',
    "get_parameters": b't{"op":"getParameters","parameterNames":["payload_kg"],"id":"r1"}',
    "get_all_parameters": b't{"op":"getParameters","parameterNames":[]}',
    "set_parameters": b't{"op":"setParameters","parameters":[{"name":"payload_kg","value":10},'
                      b'{"name":"gains.k1_1_s","value":[30,50,50],"type":"float64_array"}],"id":"s"}',
    "subscribe_parameter_updates": b't{"op":"subscribeParameterUpdates","parameterNames":["payload_kg"]}',
    "unsubscribe_parameter_updates": b't{"op":"unsubscribeParameterUpdates","parameterNames":["payload_kg"]}',
    "service_start_run": b"b" + service_call(1, 1, "json", b"{}"),
    "service_start_run_experiment": b"b" + service_call(1, 2, "json", b'{"experiment":{"duration_s":5}}'),
    "service_stop_run": b"b" + service_call(2, 3, "json", b'{"run_id":1}'),
    "bad_advertise": b't{"op":"advertise","channels":[]}',
    "bad_unknown_op": b't{"op":"dance"}',
    "bad_id_1e20": b't{"op":"subscribe","subscriptions":[{"id":1e20,"channelId":1}]}',
    "bad_overlapping_parameters": b't{"op":"setParameters","parameters":[{"name":"gains","value":{}},'
                                  b'{"name":"gains.robust","value":true}]}',
    "bad_utf8": b't{"op":"getParameters","parameterNames":["\xff\xfe"]}',
    "bad_nested_5000": b"t" + b"[" * 5000 + b"]" * 5000,
    "bad_client_publish": b"b" + bytes([1, 1, 0, 0, 0]) + b"{}",
    "bad_encoding_length": b"b" + bytes([2, 1, 0, 0, 0, 1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF]),
    "bad_short": b"b" + bytes([2, 1]),
    "bad_cbor": b"b" + service_call(1, 4, "cbor", b"\xa0"),
}


def write(target, seeds):
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    for old in os.listdir(d):
        if old.endswith(".seed"):
            os.remove(os.path.join(d, old))
    for name, data in sorted(seeds.items()):
        with open(os.path.join(d, name + ".seed"), "wb") as f:
            f.write(data)
    print(f"{target}: {len(seeds)} seeds in {os.path.relpath(d, ROOT)}/")


def main():
    with open(os.path.join(ROOT, "server", "openapi.json")) as f:
        api = json.load(f)
    http = http_seeds(api)
    clash = set(http) & set(KNOWN_BAD_HTTP)
    if clash:
        sys.exit(f"make_corpus: duplicate seed names {sorted(clash)}")
    write("fuzz_http", {**http, **KNOWN_BAD_HTTP})
    write("fuzz_experiment", experiment_seeds())
    write("fuzz_ws_message", WS_MESSAGES)
    write("fuzz_foxglove", FOXGLOVE_MESSAGES)
    write("fuzz_health", health_seeds())
    write("fuzz_sweep_spec", sweep_seeds())


if __name__ == "__main__":
    main()
