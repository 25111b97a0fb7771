//! The deployment files: `package.xml` is a valid format-3 manifest whose version is the crate's
//! and whose `exec_depend`s name every message package of `msg/`; the bash launcher starts the
//! node without ROS with the `--ros-args` the ROS 2 launch file (`launch_scripts/bevheight.launch.py`)
//! passes (namespace, node name, `use_sim_time`, log level, remaps), and it stops cleanly.

use std::io::Read as _;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Reads package.xml with Python's XML parser: `{format, name, version, build_type, exec_depend}`.
const READ_MANIFEST: &str = r#"
import json, sys
import xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
print(json.dumps({
    "format": root.get("format"),
    "name": root.findtext("name"),
    "version": root.findtext("version"),
    "build_type": root.findtext("export/build_type"),
    "exec_depend": [e.text for e in root.findall("exec_depend")],
}))
"#;

#[test]
fn package_xml_names_the_crate_and_every_message_package() {
    let out = Command::new(crate::py::python())
        .args(["-c", READ_MANIFEST, &format!("{ROOT}/package.xml")])
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "package.xml does not parse: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).expect("manifest JSON");
    assert_eq!(m["format"], "3");
    assert_eq!(m["name"], env!("CARGO_PKG_NAME"));
    assert_eq!(
        m["version"],
        env!("CARGO_PKG_VERSION"),
        "package.xml and Cargo.toml agree"
    );
    assert_eq!(m["build_type"], "ament_cargo");
    let deps: Vec<&str> = m["exec_depend"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(serde_json::Value::as_str)
        .collect();
    for entry in std::fs::read_dir(format!("{ROOT}/msg")).unwrap() {
        let package = entry.unwrap().file_name().into_string().unwrap();
        assert!(
            deps.contains(&package.as_str()),
            "msg/{package} is used on the wire but package.xml has no exec_depend on it"
        );
    }
}

#[test]
fn the_bash_launcher_starts_the_node_with_the_launch_files_ros_args() {
    let launch = std::fs::read_to_string(format!("{ROOT}/launch_scripts/bevheight.launch.py"))
        .expect("launch file");
    for flag in [
        "__ns:=",
        "__node:=",
        "use_sim_time:=",
        "--log-level",
        "image:=",
    ] {
        assert!(launch.contains(flag), "the launch file passes {flag}");
    }
    let _turn = crate::ros_node::ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut node = Command::new(format!("{ROOT}/launch_scripts/single_camera.sh"))
        .args([
            "config/bevheight.param.yaml",
            "--ros-args",
            "-r",
            "__ns:=/site",
            "-r",
            "__node:=cam_east",
            "-p",
            "use_sim_time:=true",
            "--log-level",
            "info",
            "-r",
            "image:=/cam0/image_raw",
        ])
        .env("BEVHEIGHT", env!("CARGO_BIN_EXE_bevheight"))
        .env("ROS_DOMAIN_ID", "74")
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run launch_scripts/single_camera.sh");
    let mut stderr = node.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut all = String::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = stderr.read(&mut buf) {
            if n == 0 {
                break;
            }
            all.push_str(&String::from_utf8_lossy(&buf[..n]));
            let _ = tx.send(all.clone());
        }
    });
    let t0 = Instant::now();
    let mut log = String::new();
    while !log.contains("running on ROS domain") && t0.elapsed() < Duration::from_secs(60) {
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(200)) {
            log = l;
        }
        if let Some(status) = node.try_wait().unwrap() {
            panic!("the launcher exited ({status}) before the node ran:\n{log}");
        }
    }
    assert!(
        log.contains("/site/cam_east: running on ROS domain 74"),
        "namespace and name from the launch file's remaps:\n{log}"
    );
    Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status()
        .unwrap();
    let t1 = Instant::now();
    let status = loop {
        if let Some(status) = node.try_wait().unwrap() {
            break status;
        }
        if t1.elapsed() > Duration::from_secs(15) {
            let _ = node.kill();
            panic!("the node did not stop within 15 s of SIGTERM:\n{log}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    while let Ok(l) = rx.recv_timeout(Duration::from_millis(500)) {
        log = l;
    }
    assert!(status.success(), "exit {status} after SIGTERM:\n{log}");
    assert!(log.contains("SIGTERM, shutting down"), "{log}");
}
