//! SROS2 end to end: a keystore from `scripts/make_keystore.sh` (openssl), a secured `bevheight
//! node` (`ROS_SECURITY_ENABLE=true`, `ROS_SECURITY_STRATEGY=Enforce`, `ROS_SECURITY_KEYSTORE`,
//! `--ros-args --enclave /bevheight`) and a secured `replay --realtime --enclave /player`, both
//! RustDDS with its built-in security plugins: the player gets the node's detections. Unsecured
//! peers beside it get nothing: rclpy (Fast DDS from PyPI, which has no security plugins) finds
//! neither the node's image subscription nor its parameter service, and an unsecured player
//! finds no node. The same rclpy probe does reach the node when it runs unsecured
//! (`Permissive` without a keystore), so the silence is the security's doing. Under `Enforce` a
//! missing keystore stops the node with the error naming it.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use bevheight::bag::{BagReader, ReadFilter, StorageFormat};

use crate::convert_bag::{convert_fixture, synth_fixture};

const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/models/bevheight_synth_tiny_640.bpk"
);
const KEYSTORE_SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/make_keystore.sh");
const FRAMES: usize = 3;
const DOMAIN: &str = "76";

/// An unsecured rclpy peer: waits `argv[1]` s for `/bevheight/set_parameters`, sets
/// `camera.pose.pitch` if it is there, and prints what it found.
const PROBE: &str = r#"
import json, sys, time
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
rclpy.init()
node = rclpy.create_node("unsecured_probe")
client = node.create_client(SetParameters, "/bevheight/set_parameters")
found = client.wait_for_service(timeout_sec=float(sys.argv[1]))
answer = None
if found:
    req = SetParameters.Request()
    req.parameters = [Parameter(name="camera.pose.pitch",
                                value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=12.0))]
    fut = client.call_async(req)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10.0)
    if fut.result() is not None:
        answer = [{"successful": r.successful, "reason": r.reason} for r in fut.result().results]
print(json.dumps({"service": found, "answer": answer,
                  "image_subscribers": node.count_subscribers("/camera/image/compressed")}), flush=True)
"#;

/// Security variables for a secured process (`keystore`: `ROS_SECURITY_KEYSTORE`).
fn secured(cmd: &mut Command, strategy: &str, keystore: &Path) {
    cmd.env("ROS_SECURITY_ENABLE", "true")
        .env("ROS_SECURITY_STRATEGY", strategy)
        .env("ROS_SECURITY_KEYSTORE", keystore);
}

/// Starts `bevheight node` on the test's domain with the tiny model on the bag's topics.
fn node(dir: &Path, tag: &str, setup: impl FnOnce(&mut Command)) -> (Child, std::path::PathBuf) {
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        format!(
            "/**:\n  ros__parameters:\n    model:\n      preset: bevheight_synth_tiny_640\n      \
             weights: {WEIGHTS}\n    cameras: [camera]\n    road_frame: road\n    \
             diagnostics_period_s: 0.5\n    image_transport: compressed\n    use_sim_time: true\n"
        ),
    )
    .unwrap();
    let log = dir.join(format!("node-{tag}.log"));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bevheight"));
    cmd.args(["node", "--params-file", params.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", DOMAIN)
        .env_remove("ROS_SECURITY_ENABLE")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap());
    setup(&mut cmd);
    (cmd.spawn().expect("spawn bevheight node"), log)
}

/// SIGTERM, then the node's clean exit; its log.
fn stop(mut child: Child, log: &Path) -> String {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    let text = std::fs::read_to_string(log).unwrap_or_default();
    assert!(status.success(), "node exit {status:?}:\n{text}");
    text
}

/// Waits (at most 30 s) for a node that must not start; its exit status and log.
fn refused(mut child: Child, log: &Path, what: &str) -> (std::process::ExitStatus, String) {
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{what}: the node still runs after 30 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    (status, std::fs::read_to_string(log).unwrap_or_default())
}

/// The unsecured rclpy probe's findings (waiting `secs` for the service).
fn probe(secs: f64) -> serde_json::Value {
    let out = Command::new(crate::py::rclpy())
        .args(["-c", PROBE, &secs.to_string()])
        .env("ROS_DOMAIN_ID", DOMAIN)
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .env_remove("ROS_SECURITY_ENABLE")
        .output()
        .expect("run the rclpy probe");
    assert!(
        out.status.success(),
        "probe: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("probe JSON")
}

/// `replay --realtime` of `bag` into the node, recording its detections to `out`.
fn play(bag: &Path, out: &Path, wait_s: &str, setup: impl FnOnce(&mut Command)) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bevheight"));
    cmd.arg("replay")
        .arg(bag)
        .args(["--realtime", "--rate", "0.1", "--wait-for-node", wait_s])
        .args([
            "--drain",
            "3",
            "--delay",
            "2",
            "--record",
            "/camera/detections",
        ])
        .arg("-o")
        .arg(out)
        .env("ROS_DOMAIN_ID", DOMAIN)
        .env_remove("ROS_SECURITY_ENABLE");
    setup(&mut cmd);
    cmd.output().expect("run replay --realtime")
}

#[test]
fn a_secured_node_talks_only_to_secured_peers() {
    let dir = tempfile::tempdir().unwrap();
    let keystore = dir.path().join("keystore");
    let made = Command::new("bash")
        .arg(KEYSTORE_SCRIPT)
        .arg(&keystore)
        .args(["/bevheight", "/player"])
        .output()
        .expect("run scripts/make_keystore.sh");
    assert!(
        made.status.success(),
        "make_keystore.sh: {}",
        String::from_utf8_lossy(&made.stderr)
    );
    for file in bevheight::ros::security::ENCLAVE_FILES {
        for enclave in ["bevheight", "player"] {
            let f = keystore.join("enclaves").join(enclave).join(file);
            assert!(f.is_file(), "{} missing", f.display());
        }
    }
    let root = dir.path().join("dair");
    synth_fixture(&root, FRAMES, 640, 360);
    let bag = convert_fixture(&root, &dir.path().join("in"), StorageFormat::Mcap);

    let _turn = crate::ros_node::ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);

    // Asked for under Permissive with no keystore: unsecured, said so, and reachable.
    let missing = dir.path().join("no-keystore");
    let (open, log) = node(dir.path(), "permissive", |c| {
        secured(c, "Permissive", &missing);
        c.args(["--ros-args", "--enclave", "/bevheight"]);
    });
    let reachable = probe(20.0);
    let text = stop(open, &log);
    assert!(
        text.contains("running WITHOUT security") && text.contains("no enclave folder"),
        "the fallback is logged:\n{text}"
    );
    assert_eq!(reachable["service"], true, "{reachable}");
    assert!(
        reachable["answer"].is_array(),
        "an unsecured node answers: {reachable}"
    );

    // Secured under Enforce with its enclave.
    let (secure, log) = node(dir.path(), "enforce", |c| {
        secured(c, "Enforce", &keystore);
        c.args(["--ros-args", "--enclave", "/bevheight"]);
    });
    let shut_out = probe(8.0);
    let stranger = play(&bag, &dir.path().join("unsecured-out"), "8", |_| {});
    let friend = play(&bag, &dir.path().join("secured-out"), "60", |c| {
        secured(c, "Enforce", &keystore);
        c.args(["--enclave", "/player"]);
    });
    let text = stop(secure, &log);
    assert!(
        text.contains("SROS2: enclave /bevheight"),
        "the node says it is secured:\n{text}"
    );
    assert_eq!(
        shut_out["service"], false,
        "an unsecured rclpy peer finds no parameter service: {shut_out}"
    );
    assert_eq!(shut_out["image_subscribers"], 0, "{shut_out}");
    assert!(
        !stranger.status.success() && !dir.path().join("unsecured-out").exists(),
        "an unsecured player finds no node and records nothing: {}",
        String::from_utf8_lossy(&stranger.stderr)
    );
    assert!(
        friend.status.success(),
        "secured replay --realtime: {}\nnode log:\n{text}",
        String::from_utf8_lossy(&friend.stderr)
    );
    let recorded = BagReader::open(dir.path().join("secured-out"))
        .unwrap()
        .messages(&ReadFilter::default().topic("/camera/detections"))
        .unwrap()
        .count();
    assert_eq!(
        recorded, FRAMES,
        "the secured player gets a detection per frame; node log:\n{text}"
    );
}

#[test]
fn enforce_without_a_keystore_refuses_to_start() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("absent");
    let (child, log) = node(dir.path(), "refused", |c| {
        secured(c, "Enforce", &missing);
        c.args(["--ros-args", "--enclave", "/bevheight"]);
    });
    let (status, text) = refused(child, &log, "Enforce without a keystore");
    assert!(!status.success(), "{status:?}\n{text}");
    assert!(
        text.contains("ROS_SECURITY_STRATEGY=Enforce")
            && text.contains("no enclave folder")
            && text.contains(missing.to_str().unwrap()),
        "the error names the setting and the folder:\n{text}"
    );
    assert!(!text.contains("panicked"), "{text}");
}

#[test]
fn an_enclave_whose_identity_the_ca_did_not_sign_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let (ours, theirs) = (dir.path().join("ours"), dir.path().join("theirs"));
    for ks in [&ours, &theirs] {
        let made = Command::new("bash")
            .arg(KEYSTORE_SCRIPT)
            .arg(ks)
            .arg("/bevheight")
            .output()
            .expect("run scripts/make_keystore.sh");
        assert!(made.status.success());
    }
    // An identity from another keystore's CA, and then a corrupt one.
    let enclave = ours.join("enclaves/bevheight");
    std::fs::copy(
        theirs.join("enclaves/bevheight/cert.pem"),
        enclave.join("cert.pem"),
    )
    .unwrap();
    std::fs::copy(
        theirs.join("enclaves/bevheight/key.pem"),
        enclave.join("key.pem"),
    )
    .unwrap();
    for (tag, corrupt) in [("foreign", false), ("corrupt", true)] {
        if corrupt {
            std::fs::write(
                enclave.join("cert.pem"),
                "-----BEGIN CERTIFICATE-----\nnot base64\n",
            )
            .unwrap();
        }
        let (child, log) = node(dir.path(), tag, |c| {
            secured(c, "Enforce", &ours);
            c.args(["--ros-args", "--enclave", "/bevheight"]);
        });
        let (status, text) = refused(child, &log, tag);
        assert!(!status.success(), "{tag}: {status:?}\n{text}");
        assert!(
            text.contains("refused the enclave") && text.contains(enclave.to_str().unwrap()),
            "{tag}: the error names the enclave:\n{text}"
        );
        assert!(!text.contains("panicked"), "{tag}: {text}");
    }
}
