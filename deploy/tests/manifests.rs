//! Every deployment file parses, and the files agree with each other and
//! with the binaries: names, ports, images, the token's path, and every flag
//! (checked against the real `--help` of the built binaries).

use std::collections::BTreeSet;
use std::path::PathBuf;

use deploy::{
    cluster_binaries, deploy_dir, help_flags, long_flags, read_text, read_yaml_documents,
};
use serde_yaml::Value;

const TOKEN_PATH: &str = "/run/secrets/worker_token";

fn compose() -> Value {
    let mut docs = read_yaml_documents(&deploy_dir().join("docker-compose.yml")).expect("compose");
    assert_eq!(docs.len(), 1, "docker-compose.yml is one document");
    docs.remove(0)
}

fn k8s_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(deploy_dir().join("k8s"))
        .expect("deploy/k8s exists")
        .map(|e| e.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml" || e == "yml"))
        .collect();
    files.sort();
    files
}

fn k8s_docs() -> Vec<Value> {
    k8s_files()
        .iter()
        .flat_map(|p| read_yaml_documents(p).expect("manifest parses"))
        .collect()
}

fn find<'a>(docs: &'a [Value], kind: &str, name: &str) -> &'a Value {
    docs.iter()
        .find(|d| d["kind"].as_str() == Some(kind) && d["metadata"]["name"].as_str() == Some(name))
        .unwrap_or_else(|| panic!("no {kind} named {name} in deploy/k8s"))
}

fn strings(v: &Value) -> Vec<String> {
    v.as_sequence()
        .unwrap_or_else(|| panic!("expected a list, found {v:?}"))
        .iter()
        .map(|s| match s {
            Value::String(s) => s.clone(),
            Value::Number(n) => n.to_string(),
            other => panic!("expected a string in the list, found {other:?}"),
        })
        .collect()
}

/// The value following `flag` in an argument list.
fn flag_value<'a>(args: &'a [String], flag: &str) -> &'a str {
    let i = args
        .iter()
        .position(|a| a == flag)
        .unwrap_or_else(|| panic!("{flag} missing from {args:?}"));
    args.get(i + 1)
        .unwrap_or_else(|| panic!("{flag} has no value in {args:?}"))
}

fn port_of(addr: &str) -> u16 {
    addr.rsplit_once(':')
        .and_then(|(_, p)| p.parse().ok())
        .unwrap_or_else(|| panic!("{addr} is not host:port"))
}

fn only_container(pod_spec: &Value) -> &Value {
    let containers = pod_spec["containers"].as_sequence().expect("containers");
    assert_eq!(containers.len(), 1, "one container per pod");
    &containers[0]
}

/// The mount path of the volume that the pod spec fills from `secret`.
fn secret_mount_path(pod_spec: &Value, secret: &str, key: &str) -> String {
    let volume = pod_spec["volumes"]
        .as_sequence()
        .expect("volumes")
        .iter()
        .find(|v| v["secret"]["secretName"].as_str() == Some(secret))
        .unwrap_or_else(|| panic!("no volume from Secret {secret}"));
    let items = volume["secret"]["items"]
        .as_sequence()
        .expect("secret items");
    assert_eq!(items.len(), 1, "the token volume holds one file");
    assert_eq!(items[0]["key"].as_str(), Some(key));
    let file = items[0]["path"].as_str().expect("item path");
    let name = volume["name"].as_str().expect("volume name");
    let mount = only_container(pod_spec)["volumeMounts"]
        .as_sequence()
        .expect("volumeMounts")
        .iter()
        .find(|m| m["name"].as_str() == Some(name))
        .unwrap_or_else(|| panic!("volume {name} is not mounted"));
    assert_eq!(
        mount["readOnly"].as_bool(),
        Some(true),
        "the token is mounted read-only"
    );
    format!("{}/{file}", mount["mountPath"].as_str().expect("mountPath"))
}

fn assert_requests(container: &Value) {
    let requests = &container["resources"]["requests"];
    assert!(
        requests["cpu"].as_str().is_some(),
        "cpu request: {container:?}"
    );
    assert!(
        requests["memory"].as_str().is_some(),
        "memory request: {container:?}"
    );
}

fn assert_non_root(pod_spec: &Value) {
    let sc = &pod_spec["securityContext"];
    assert_eq!(sc["runAsNonRoot"].as_bool(), Some(true));
    assert_eq!(sc["runAsUser"].as_u64(), Some(65532), "the images' USER");
    assert_eq!(sc["runAsGroup"].as_u64(), Some(65532));
    assert_eq!(
        sc["fsGroup"].as_u64(),
        Some(65532),
        "the token and results stay readable"
    );
}

#[test]
fn every_manifest_parses_and_names_its_kind() {
    let files = k8s_files();
    assert!(
        files.len() >= 3,
        "worker, master and secret manifests: {files:?}"
    );
    let mut seen = BTreeSet::new();
    for path in &files {
        let docs = read_yaml_documents(path).expect("parses");
        assert!(!docs.is_empty(), "{} holds no manifest", path.display());
        for d in &docs {
            let field = |v: &Value| v.as_str().map(str::to_string);
            let (api, kind, name) = (
                field(&d["apiVersion"]),
                field(&d["kind"]),
                field(&d["metadata"]["name"]),
            );
            assert!(
                api.is_some() && kind.is_some() && name.is_some(),
                "{}: {d:?}",
                path.display()
            );
            let what = format!("{kind:?} {name:?}");
            assert!(seen.insert((kind, name)), "{what} defined twice");
        }
    }
    let kinds: BTreeSet<_> = seen.iter().filter_map(|(k, _)| k.as_deref()).collect();
    for kind in [
        "Deployment",
        "Service",
        "Job",
        "Secret",
        "PersistentVolumeClaim",
    ] {
        assert!(kinds.contains(kind), "no {kind} among {kinds:?}");
    }
}

#[test]
fn worker_deployment_matches_compose_and_its_headless_service() {
    let docs = k8s_docs();
    let compose = compose();
    let compose_worker = &compose["services"]["worker"];
    let compose_args = strings(&compose_worker["command"]);
    let port = port_of(flag_value(&compose_args, "--listen"));

    let deployment = find(&docs, "Deployment", "tolman-worker");
    let pod = &deployment["spec"]["template"]["spec"];
    let labels = &deployment["spec"]["template"]["metadata"]["labels"];
    let selector = &deployment["spec"]["selector"]["matchLabels"];
    for (k, v) in selector.as_mapping().expect("matchLabels") {
        assert_eq!(&labels[k], v, "the Deployment selects its own pods");
    }
    assert_non_root(pod);
    let c = only_container(pod);
    assert_eq!(
        c["image"], compose_worker["image"],
        "same worker image as compose"
    );
    let args = strings(&c["args"]);
    let listen = flag_value(&args, "--listen");
    assert!(
        listen.starts_with("0.0.0.0:"),
        "workers bind all interfaces: {listen}"
    );
    assert_eq!(port_of(listen), port, "same port as compose");
    assert_eq!(flag_value(&args, "--token-file"), TOKEN_PATH);
    assert_eq!(
        secret_mount_path(pod, "tolman-worker-token", "token"),
        TOKEN_PATH
    );
    let secret = find(&docs, "Secret", "tolman-worker-token");
    assert!(secret["stringData"]["token"].is_string() || secret["data"]["token"].is_string());
    let ports = c["ports"].as_sequence().expect("ports");
    assert!(ports
        .iter()
        .any(|p| p["containerPort"].as_u64() == Some(port.into())
            && p["name"].as_str() == Some("grpc")));
    for probe in ["readinessProbe", "livenessProbe"] {
        assert_eq!(
            c[probe]["grpc"]["port"].as_u64(),
            Some(port.into()),
            "{probe} asks grpc.health.v1 on the worker's port"
        );
    }
    assert_requests(c);
    let threads: u64 = flag_value(&args, "--threads").parse().expect("--threads N");
    let cpu: u64 = c["resources"]["requests"]["cpu"]
        .as_str()
        .unwrap_or("")
        .parse()
        .expect("whole CPUs");
    assert_eq!(threads, cpu, "one evaluation thread per requested CPU");

    let service = find(&docs, "Service", "tolman-worker");
    assert_eq!(
        service["spec"]["clusterIP"].as_str(),
        Some("None"),
        "headless"
    );
    for (k, v) in service["spec"]["selector"].as_mapping().expect("selector") {
        assert_eq!(&labels[k], v, "the Service selects the worker pods");
    }
    let sp = &service["spec"]["ports"][0];
    assert_eq!(sp["port"].as_u64(), Some(port.into()));
    assert_eq!(sp["targetPort"].as_str(), Some("grpc"));
}

#[test]
fn master_job_resolves_the_headless_service_with_the_token() {
    let docs = k8s_docs();
    let compose = compose();
    let job = find(&docs, "Job", "tolman-master");
    let pod = &job["spec"]["template"]["spec"];
    assert_eq!(pod["restartPolicy"].as_str(), Some("Never"));
    assert_non_root(pod);
    let c = only_container(pod);
    assert_eq!(
        c["image"], compose["services"]["master"]["image"],
        "same master image as compose"
    );
    let args = strings(&c["args"]);
    assert_eq!(args.first().map(String::as_str), Some("run"));
    let workers = flag_value(&args, "--workers");
    let (host, _) = workers.rsplit_once(':').expect("host:port");
    let service = find(&docs, "Service", host);
    assert_eq!(
        service["spec"]["clusterIP"].as_str(),
        Some("None"),
        "{host} is headless"
    );
    assert_eq!(
        Some(u64::from(port_of(workers))),
        service["spec"]["ports"][0]["port"].as_u64(),
        "the master dials the Service's port"
    );
    assert_eq!(flag_value(&args, "--token-file"), TOKEN_PATH);
    assert_eq!(
        secret_mount_path(pod, "tolman-worker-token", "token"),
        TOKEN_PATH
    );
    let out = flag_value(&args, "--out");
    let mount = c["volumeMounts"]
        .as_sequence()
        .expect("volumeMounts")
        .iter()
        .find(|m| m["mountPath"].as_str() == Some(out))
        .unwrap_or_else(|| panic!("--out {out} is not a mounted volume"));
    let volume = pod["volumes"]
        .as_sequence()
        .expect("volumes")
        .iter()
        .find(|v| v["name"] == mount["name"])
        .expect("the results volume");
    let claim = volume["persistentVolumeClaim"]["claimName"]
        .as_str()
        .expect("a claim");
    find(&docs, "PersistentVolumeClaim", claim);
    assert_requests(c);
}

#[test]
fn compose_file_wires_the_token_health_checks_and_results() {
    let compose = compose();
    let services = &compose["services"];
    let worker = &services["worker"];
    let master = &services["master"];
    let secret_names: Vec<_> = compose["secrets"]
        .as_mapping()
        .expect("top-level secrets")
        .keys()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(secret_names, ["worker_token"]);
    for s in [worker, master] {
        assert_eq!(strings(&s["secrets"]), ["worker_token"]);
    }

    let wargs = strings(&worker["command"]);
    let listen = flag_value(&wargs, "--listen");
    assert!(
        listen.starts_with("0.0.0.0:"),
        "reachable on the compose network: {listen}"
    );
    assert_eq!(flag_value(&wargs, "--token-file"), TOKEN_PATH);
    let health = strings(&worker["healthcheck"]["test"]);
    assert_eq!(
        health[..2],
        ["CMD", "/usr/local/bin/worker-health"],
        "no shell in the image"
    );
    assert_eq!(port_of(flag_value(&health, "--addr")), port_of(listen));
    assert_eq!(flag_value(&health, "--token-file"), TOKEN_PATH);

    let margs = strings(&master["command"]);
    assert_eq!(margs.first().map(String::as_str), Some("run"));
    let workers = flag_value(&margs, "--workers");
    assert_eq!(
        workers,
        format!("worker:{}", port_of(listen)),
        "the service name, the port"
    );
    assert_eq!(flag_value(&margs, "--token-file"), TOKEN_PATH);
    let out = flag_value(&margs, "--out");
    let volumes = strings(&master["volumes"]);
    assert!(
        volumes.contains(&format!("results:{out}")),
        "{out} on the results volume"
    );
    assert!(compose["volumes"]["results"].is_mapping());
    assert_eq!(
        master["depends_on"]["worker"]["condition"].as_str(),
        Some("service_healthy")
    );
    let net = &compose["networks"]["cluster"];
    assert_eq!(net["internal"].as_bool(), Some(true), "a private network");
}

#[test]
fn no_shipped_file_starts_a_worker_insecure() {
    let compose = compose();
    assert!(!strings(&compose["services"]["worker"]["command"]).contains(&"--insecure".into()));
    for d in k8s_docs() {
        if let Some(containers) = d["spec"]["template"]["spec"]["containers"].as_sequence() {
            for c in containers {
                if !c["args"].is_null() {
                    assert!(!strings(&c["args"]).contains(&"--insecure".into()), "{c:?}");
                }
            }
        }
    }
    let script = read_text(&deploy_dir().join("slurm/tolman.sbatch")).expect("slurm script");
    for line in script.lines().filter(|l| !l.trim_start().starts_with('#')) {
        assert!(!line.contains("--insecure"), "slurm script: {line}");
    }
}

#[test]
fn images_are_from_scratch_non_root_with_no_syntax_line() {
    let script = read_text(&deploy_dir().join("build-images.sh")).expect("build script");
    for (image, entry) in [("worker", "worker"), ("master", "master")] {
        let path = deploy_dir().join(format!("{image}.Dockerfile"));
        let text = read_text(&path).expect("Dockerfile");
        let lines: Vec<&str> = text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .collect();
        assert_eq!(lines.first(), Some(&"FROM scratch"), "{}", path.display());
        assert_eq!(lines.iter().filter(|l| l.starts_with("FROM")).count(), 1);
        // A parser directive (`# syntax=...`) makes the builder pull a frontend.
        let directive = text.lines().any(|l| {
            let l = l.trim_start().to_ascii_lowercase();
            l.strip_prefix('#')
                .map(|rest| rest.trim_start().replace(' ', ""))
                .is_some_and(|rest| rest.starts_with("syntax="))
        });
        assert!(
            !directive,
            "{}: a `# syntax=` line makes docker pull",
            path.display()
        );
        assert!(lines.contains(&"USER 65532:65532"));
        assert!(lines.contains(&format!("ENTRYPOINT [\"/usr/local/bin/{entry}\"]").as_str()));
        let built = format!("build_image {image} {entry}");
        assert!(
            script.lines().any(|l| l.starts_with(&built)),
            "build-images.sh stages {entry}"
        );
        assert!(
            script.contains(&format!("tolman-{image}:local")),
            "build-images.sh documents the tag the manifests use"
        );
    }
    let compose = compose();
    assert_eq!(
        compose["services"]["worker"]["image"].as_str(),
        Some("tolman-worker:local")
    );
    assert_eq!(
        compose["services"]["master"]["image"].as_str(),
        Some("tolman-master:local")
    );
    assert!(
        script.contains("build_image worker worker worker-health"),
        "the health probe ships in the worker image"
    );
}

/// The long flags of an argument list.
fn flags_of(args: &[String]) -> BTreeSet<String> {
    args.iter()
        .filter(|a| a.starts_with("--"))
        .flat_map(|a| long_flags(a))
        .collect()
}

fn assert_subset(used: &BTreeSet<String>, known: &BTreeSet<String>, what: &str) {
    let unknown: Vec<_> = used.difference(known).collect();
    assert!(
        unknown.is_empty(),
        "{what} uses flags the binary lacks: {unknown:?} (it has {known:?})"
    );
}

#[test]
fn every_flag_in_compose_and_k8s_exists_in_the_binaries() {
    let Some(bin) = cluster_binaries("flags of compose and k8s").expect("master and worker build")
    else {
        return;
    };
    let worker = help_flags(&bin.join("worker"), &[]).expect("worker --help");
    let health = help_flags(&bin.join("worker-health"), &[]).expect("worker-health --help");
    let master_run = help_flags(&bin.join("master"), &["run"]).expect("master run --help");
    assert!(
        worker.contains("--listen") && master_run.contains("--workers"),
        "help parsed"
    );

    let compose = compose();
    let services = &compose["services"];
    assert_subset(
        &flags_of(&strings(&services["worker"]["command"])),
        &worker,
        "compose worker",
    );
    let health_cmd = strings(&services["worker"]["healthcheck"]["test"]);
    assert_subset(&flags_of(&health_cmd[2..]), &health, "compose healthcheck");
    let margs = strings(&services["master"]["command"]);
    assert_eq!(margs[0], "run");
    assert_subset(&flags_of(&margs[1..]), &master_run, "compose master");

    let docs = k8s_docs();
    let wargs = strings(
        &only_container(&find(&docs, "Deployment", "tolman-worker")["spec"]["template"]["spec"])
            ["args"],
    );
    assert_subset(&flags_of(&wargs), &worker, "k8s worker");
    let jargs = strings(
        &only_container(&find(&docs, "Job", "tolman-master")["spec"]["template"]["spec"])["args"],
    );
    assert_eq!(jargs[0], "run");
    assert_subset(&flags_of(&jargs[1..]), &master_run, "k8s master");
}
