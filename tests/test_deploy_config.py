"""The deploy/ files agree with the code (issue 6): the compose file, the
Kubernetes manifests, the Dockerfile, the entrypoint and the router config are
parsed and checked against the service names, ports, entry points, flags and
environment variables the code really has. No Docker engine or cluster runs."""
from __future__ import annotations

import importlib
import importlib.util
import os
import re
import tomllib
from importlib.metadata import version

import pytest
import yaml
import zenoh

from subcdm.agent.identity import hostname_ordinal, parse_id_spec
from subcdm.orchestrator.deployment import acl
from subcdm.orchestrator.cli import build_parser

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, "deploy")
ZENOH_PORT = 7447
ZENOH_VERSION = version("eclipse-zenoh")
SECRET_FILES = {"router.txt", "orchestrator.txt", "world.txt", "gate.txt", "claim.txt",
                "recorder.txt", "robots.txt"}


def read(*parts) -> str:
    with open(os.path.join(ROOT, *parts), encoding="utf-8") as fh:
        return fh.read()


def code_env_vars() -> set:
    """Every SUBCDM_* variable the Python code reads."""
    names = set()
    for pkg in ("core", "agent", "world", "orchestrator"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if f.endswith(".py"):
                    names |= set(re.findall(r"SUBCDM_[A-Z_]+", read(dirpath, f)))
    return names


def entrypoint_roles() -> dict:
    """role -> the program the entrypoint runs for it."""
    text = read("deploy", "entrypoint.sh")
    roles = {}
    for m in re.finditer(r"^  ([a-z|-]+)\)\n(.*?);;", text, re.S | re.M):
        exec_line = re.search(r"exec (.+)", m.group(2))
        for role in m.group(1).split("|"):
            roles[role] = exec_line.group(1).strip() if exec_line else None
    return roles


def check_role_args(argv: list, where: str):
    """A container's command: a known role, and arguments its program accepts."""
    roles = entrypoint_roles()
    role, rest = argv[0], [str(a) for a in argv[1:]]
    assert role in roles and role not in ("help", "-h", "--help"), f"{where}: unknown role {role!r}"
    program = roles[role]
    m = re.match(r"python -m ([\w.]+)", program)
    if m:
        assert importlib.util.find_spec(m.group(1)) is not None, f"{where}: no module {m.group(1)}"
        mod = importlib.import_module(m.group(1))
        main = getattr(mod, "main", None) or importlib.import_module(m.group(1) + ".node").main
        assert callable(main), where
    if role == "orchestrator":
        # the entrypoint adds --connect and --run-id; the parser must take it all
        scripts = tomllib.loads(read("pyproject.toml"))["project"]["scripts"]
        assert program.startswith("subcdm run") and scripts["subcdm"] == "subcdm.orchestrator.entry:main"   # which runs subcdm.orchestrator.cli.main
        args = build_parser().parse_args(["run", "--connect", f"tcp/router:{ZENOH_PORT}",
                                          "--run-id", "r1", *rest])
        assert args.func.__name__ == "cmd_run"
        return args
    return None


def interpolate(value, env=None):
    """Compose ${NAME:-default} with the defaults (or ``env``)."""
    env = env or {}
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: env.get(m.group(1), m.group(2)), str(value))


def yaml_docs(path):
    with open(path, encoding="utf-8") as fh:
        return [d for d in yaml.safe_load_all(fh) if d]


# -- compose ------------------------------------------------------------------
@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load(read("deploy", "compose.yaml"))


def test_compose_services_images_and_ports(compose):
    services = compose["services"]
    assert set(services) == {"router", "orchestrator", "world", "gate", "agent"}
    router = services["router"]
    # by default the official image, of the Zenoh version the Python package speaks;
    # a variable replaces it (deploy/containers.sh: a zenohd image built here)
    assert interpolate(router["image"]) == f"eclipse/zenoh:{ZENOH_VERSION}"
    assert interpolate(router["image"], {"SUBCDM_ROUTER_IMAGE": "x/y:1"}) == "x/y:1"
    (published,) = router["ports"]
    assert interpolate(published) == f"{ZENOH_PORT}:{ZENOH_PORT}"
    conf = router["command"][router["command"].index("-c") + 1]
    mounts = {interpolate(v).split(":")[1]: interpolate(v).split(":")[0] for v in router["volumes"]}
    assert mounts[conf] == "./zenoh/router.json5"
    # the router's dictionary is a secret, where the generated config reads it
    dictionary = acl.router_config()["transport"]["auth"]["usrpwd"]["dictionary_file"]
    (secret,) = router["secrets"]
    assert secret["target"] == dictionary
    assert interpolate(compose["secrets"][secret["source"]]["file"]) == "./secrets/router.txt"
    for name in ("orchestrator", "world", "gate", "agent"):
        s = services[name]
        assert s["build"]["dockerfile"] == "deploy/Dockerfile"
        assert os.path.exists(os.path.join(DEPLOY, s["build"]["context"], s["build"]["dockerfile"]))
        # every process reaches the router service on the Zenoh port
        assert interpolate(s["environment"]["SUBCDM_CONNECT"]) == f"tcp/router:{ZENOH_PORT}"
        assert "router" in s["depends_on"]


def test_compose_commands_roles_and_environment(compose):
    services = compose["services"]
    known = code_env_vars()
    secrets = compose["secrets"]
    for name in ("orchestrator", "world", "gate", "agent"):
        s = services[name]
        cmd = [interpolate(a) for a in s["command"]]
        args = check_role_args(cmd, f"compose service {name}")
        assert cmd[0] == {"orchestrator": "orchestrator", "world": "world", "gate": "gate",
                          "agent": "agents"}[name]
        env = s["environment"]
        assert set(env) <= known, f"{name}: variables the code never reads: {set(env) - known}"
        assert interpolate(env["SUBCDM_RUN"])
        # its credentials: a compose secret from one of the generated files
        (secret,) = s["secrets"]
        assert env["SUBCDM_CREDENTIALS"] == f"/run/secrets/{secret}"
        assert os.path.basename(interpolate(secrets[secret]["file"])) in SECRET_FILES
        if name == "orchestrator":
            assert args.external_agents and args.external_world
            agent = services["agent"]
            replicas = int(interpolate(agent["deploy"]["replicas"]))
            # podman-compose honours replicas only with the mode spelled out
            assert agent["deploy"]["mode"] == "replicated"
            per_container = int(interpolate(agent["command"][agent["command"].index("--claim") + 1]))
            assert int(args.robots) == replicas * per_container, "the defaults add up"
            mounts = {interpolate(v).split(":")[1]: interpolate(v).split(":")[0] for v in s["volumes"]}
            assert mounts["/results"] == "./results" and args.out == "/results"
            # the run config file: committed, and a valid config
            assert mounts[args.config] == "./run.toml"
            from subcdm.core.config import load
            load(os.path.join(DEPLOY, "run.toml"))
    assert services["agent"]["secrets"] == ["claim"], "compose agents claim their ids"


# -- Kubernetes -----------------------------------------------------------------
@pytest.fixture(scope="module")
def kustomization():
    return yaml.safe_load(read("deploy", "kustomization.yaml"))


@pytest.fixture(scope="module")
def manifests(kustomization):
    objs = []
    for res in kustomization["resources"]:
        path = os.path.join(DEPLOY, res)
        assert os.path.exists(path), res
        objs += yaml_docs(path)
    return {(o["kind"], o["metadata"]["name"]): o for o in objs}


def containers(obj):
    return obj["spec"]["template"]["spec"]["containers"]


def test_secret_volumes_are_owner_read_only(manifests):
    """defaultMode 0400 on every secret volume; a pod that runs as a non-root
    user also has that user's group as fsGroup (the kubelet adds group read on
    a read-only volume, so the credential is 0440 root:<fsGroup>)."""
    seen = 0
    for (kind, name), o in manifests.items():
        spec = o.get("spec", {}).get("template", {}).get("spec", {})
        for v in spec.get("volumes", []):
            if "secret" not in v:
                continue
            seen += 1
            assert v["secret"].get("defaultMode") == 0o400, (name, v)
            ctx = spec.get("securityContext", {})
            if ctx.get("runAsUser"):
                assert ctx.get("fsGroup") == ctx.get("runAsGroup"), (name, ctx)
    assert seen >= 5


def test_manifests_names_ports_and_generated_objects(manifests, kustomization):
    ns = kustomization["namespace"]
    assert ("Namespace", ns) in manifests
    for (kind, name), o in manifests.items():
        if kind != "Namespace":
            assert o["metadata"].get("namespace") == ns, (kind, name)
    # config map and secrets come from the generators, from real or generated files
    generated = {g["name"]: g for g in kustomization["configMapGenerator"]}
    generated.update({g["name"]: g for g in kustomization["secretGenerator"]})
    for g in generated.values():
        for spec in g["files"]:
            src = spec.split("=", 1)[1]
            if src.startswith("secrets/"):
                assert os.path.basename(src) in SECRET_FILES, src
            else:
                assert os.path.exists(os.path.join(DEPLOY, src)), src
    used = set()
    for o in manifests.values():
        if "template" not in o.get("spec", {}):
            continue
        for v in o["spec"]["template"]["spec"].get("volumes", []):
            name = (v.get("configMap") or {}).get("name") or (v.get("secret") or {}).get("secretName")
            if name:
                used.add(name)
    assert used <= set(generated), used - set(generated)
    # the router: the official image, its config and dictionary where the config says
    router = manifests[("Deployment", "subcdm-router")]
    (z,) = containers(router)
    assert z["image"] == f"eclipse/zenoh:{ZENOH_VERSION}"
    assert [p["containerPort"] for p in z["ports"]] == [ZENOH_PORT]
    conf = z["args"][z["args"].index("-c") + 1]
    mounts = {m["mountPath"]: m for m in z["volumeMounts"]}
    assert mounts[conf]["subPath"] == "router.json5"
    dictionary = acl.router_config()["transport"]["auth"]["usrpwd"]["dictionary_file"]
    assert dictionary in mounts
    svc = manifests[("Service", "subcdm-router")]
    assert svc["spec"]["selector"] == router["spec"]["template"]["metadata"]["labels"]
    assert [(p["port"], p["targetPort"]) for p in svc["spec"]["ports"]] == [(ZENOH_PORT, ZENOH_PORT)]
    run = manifests[("ConfigMap", "subcdm-run")]["data"]
    assert run["SUBCDM_CONNECT"] == f"tcp/{svc['metadata']['name']}:{ZENOH_PORT}"
    assert set(run) <= code_env_vars()


def test_manifests_roles_environment_and_robot_ids(manifests, kustomization):
    known = code_env_vars()
    image = kustomization["images"][0]["name"]
    run = manifests[("ConfigMap", "subcdm-run")]
    orchestrator_args = None
    for (kind, name), o in manifests.items():
        if kind not in ("Job", "StatefulSet"):
            continue
        (c,) = containers(o)
        assert c["image"].split(":")[0] == image, name
        # as the image's user from the start (the entrypoint drops root only under compose)
        sc = o["spec"]["template"]["spec"]["securityContext"]
        assert sc["runAsNonRoot"] and sc["runAsUser"] == 10001, name
        args = check_role_args(c["args"], f"{kind} {name}")
        if args is not None:
            orchestrator_args = args
        assert [e["configMapRef"]["name"] for e in c["envFrom"]] == [run["metadata"]["name"]]
        env = {e["name"]: e["value"] for e in c.get("env", [])}
        assert set(env) <= known, f"{name}: {set(env) - known}"
        mount = {m["name"]: m["mountPath"] for m in c["volumeMounts"]}["credentials"]
        assert os.path.dirname(env["SUBCDM_CREDENTIALS"]) == mount
    assert orchestrator_args.external_agents and orchestrator_args.external_world
    sts = manifests[("StatefulSet", "subcdm-agent")]
    assert sts["spec"]["replicas"] == int(orchestrator_args.robots)
    assert sts["spec"]["podManagementPolicy"] == "Parallel"
    headless = manifests[("Service", sts["spec"]["serviceName"])]
    assert headless["spec"]["clusterIP"] == "None"
    # pod <name>-<k> is robot k
    (c,) = containers(sts)
    spec = {e["name"]: e["value"] for e in c["env"]}["SUBCDM_ROBOT_ID"]
    os.environ["HOSTNAME"], old = f"{sts['metadata']['name']}-17", os.environ.get("HOSTNAME")
    try:
        fixed, claim, want = parse_id_spec(spec)
        assert want == 17 and hostname_ordinal() == 17
    finally:
        if old is None:
            os.environ.pop("HOSTNAME")
        else:
            os.environ["HOSTNAME"] = old


# -- image, entrypoint, router config, docs ------------------------------------------
def test_dockerfile_installs_the_packages_and_the_entrypoint():
    text = read("deploy", "Dockerfile")
    # every folder the one installed package is built from (package-dir)
    dirs = tomllib.loads(read("pyproject.toml"))["tool"]["setuptools"]["package-dir"].values()
    assert set(dirs) == {"subcdm", "core", "agent", "world", "orchestrator"}
    for d in dirs:
        assert re.search(rf"^COPY {d} ", text, re.M), d
    # the dependencies in a layer of their own, then the project without them
    assert re.search(r"^ && pip install -r requirements.txt$", text, re.M)
    assert re.search(r"^RUN pip install --no-deps --no-build-isolation \.$", text, re.M)
    assert re.search(r"^COPY deploy/entrypoint.sh (\S+)", text, re.M).group(1) == \
        "/usr/local/bin/subcdm-entrypoint"
    assert 'ENTRYPOINT ["subcdm-entrypoint"]' in text
    assert f"EXPOSE {ZENOH_PORT}" in text
    roles = entrypoint_roles()
    assert {"orchestrator", "world", "gate", "agent", "agents", "router", "acl"} <= set(roles)
    for role, program in roles.items():
        m = re.match(r"python -m ([\w.]+)", program or "")
        if m:
            assert importlib.util.find_spec(m.group(1)) is not None, role


def test_router_config_is_generated_and_parses():
    text = read("deploy", "zenoh", "router.json5")
    assert text == acl.render(acl.router_config(100)), \
        "deploy/zenoh/router.json5 is stale: python -m subcdm.orchestrator.deployment.acl router-config > it"
    zenoh.Config.from_file(os.path.join(DEPLOY, "zenoh", "router.json5"))
    conf = acl.router_config(100)
    assert conf["listen"]["endpoints"] == [f"tcp/[::]:{ZENOH_PORT}"]
    a = conf["access_control"]
    assert a["enabled"] and a["default_permission"] == "deny"
    rules = {r["id"] for r in a["rules"]}
    subjects = {s["id"] for s in a["subjects"]}
    assert subjects == set(acl.users(100))
    for p in a["policies"]:
        assert set(p["rules"]) <= rules and set(p["subjects"]) <= subjects
    assert {p["subjects"][0] for p in a["policies"]} == subjects
    owner = {r: p["id"] for p in a["policies"] for r in p["rules"]}
    # only the orchestrator may put on ctl; nobody may put on everything
    for r in a["rules"]:
        if "put" in r["messages"] and "ingress" in r["flows"]:
            assert "subcdm/**" not in r["key_exprs"] and "**" not in r["key_exprs"], r["id"]
            hits = [k for k in r["key_exprs"] if k.endswith("/ctl")]
            assert not hits or owner[r["id"]] == "orchestrator", r["id"]


def test_build_script_builds_the_matching_zenohd():
    text = read("deploy", "build-zenohd.sh")
    assert 'version("eclipse-zenoh")' in text
    assert re.search(r"cargo install zenohd --version \"=\$ZENOHD_VERSION\" --locked", text)
    assert "zenohd-$ZENOHD_VERSION" in text


def test_readme_documents_every_variable_and_port():
    text = read("deploy", "README.md")
    for name in sorted(code_env_vars()):
        assert name in text, f"deploy/README.md does not mention {name}"
    assert str(ZENOH_PORT) in text and "30447" in text
    assert re.search(r"threat model", text, re.I)


# -- Kubernetes schemas (offline) -------------------------------------------------
def test_manifests_validate_against_the_kubernetes_schemas(manifests, kustomization):
    """Every object of the manifests, and the ConfigMap/Secrets that the
    kustomization generates, against the OpenAPI schemas that the
    kubernetes-validate package bundles (no cluster, no network), strictly:
    an unknown field is an error too."""
    import copy

    import kubernetes_validate as kv
    version = kv.latest_version()
    objs = list(manifests.values())
    ns = kustomization["namespace"]
    for g in kustomization["configMapGenerator"]:
        objs.append({"apiVersion": "v1", "kind": "ConfigMap",
                     "metadata": {"name": g["name"], "namespace": ns},
                     "data": {spec.split("=", 1)[0]: "x" for spec in g["files"]}})
    for g in kustomization["secretGenerator"]:
        objs.append({"apiVersion": "v1", "kind": "Secret", "type": "Opaque",
                     "metadata": {"name": g["name"], "namespace": ns},
                     "data": {spec.split("=", 1)[0]: "eA==" for spec in g["files"]}})
    for o in objs:
        kv.validate(o, version, strict=True)
    # the validator does reject what a cluster would: a wrong type, an unknown field
    sts = copy.deepcopy(manifests[("StatefulSet", "subcdm-agent")])
    sts["spec"]["replicas"] = "100"
    with pytest.raises(kv.ValidationError):
        kv.validate(sts, version, strict=True)
    job = copy.deepcopy(manifests[("Job", "subcdm-orchestrator")])
    job["spec"]["template"]["spec"]["containers"][0]["argz"] = []
    with pytest.raises(kv.ValidationError):
        kv.validate(job, version, strict=True)


def test_no_instructions_make_secrets_world_readable():
    """Secrets stay mode 0600 (orchestrator/deployment/acl.py writes them so); nothing
    in deploy/ or the README tells an operator to open them to every user."""
    world_readable = re.compile(r"chmod\s+(-R\s+)?(a\+r|o\+r|\+r|[0-7]?[0-7][0-7][4-7]\b)")
    for parts in (("deploy", "README.md"), ("README.md",), ("deploy", "compose.yaml"),
                  ("deploy", "entrypoint.sh"), ("deploy", "Dockerfile")):
        text = read(*parts)
        assert not world_readable.search(text), (parts, world_readable.search(text).group(0))
    # the entrypoint hands each container a private 0600 copy (tests/test_deploy_containers.py
    # checks it inside a real container); the README says the files stay 0600
    assert "0600" in read("deploy", "README.md")
