//! SROS2: DDS-Security settings read as rcl reads them, and the DDS participant built with them.
//!
//! | variable / argument | effect |
//! |---|---|
//! | `ROS_SECURITY_ENABLE` | exactly `true` turns security on; anything else leaves it off |
//! | `ROS_SECURITY_STRATEGY` | `Enforce`: no usable enclave is an error; otherwise (`Permissive`) the node runs unsecured with a warning |
//! | `ROS_SECURITY_KEYSTORE` | the keystore; the enclave folder is `<keystore>/enclaves/<enclave>` |
//! | `ROS_SECURITY_ENCLAVE_OVERRIDE` | the enclave folder itself, in place of the keystore lookup |
//! | `--ros-args --enclave NAME` (`-e`) | the enclave's name, an absolute path such as `/bevheight` (default `/`) |
//!
//! An enclave folder holds the six files of the ROS layout (`rmw_dds_common`'s names):
//! [`ENCLAVE_FILES`]. `scripts/make_keystore.sh` makes a keystore with `openssl`. The
//! participant then runs RustDDS's built-in plugins (PKI-DH authentication, permissions,
//! AES-GCM-GMAC): only participants whose identity the CA signed and whose permissions allow
//! it see the node's topics or call its services.

use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};

use ros2_client::dds::rustdds::{
    DomainParticipant, DomainParticipantBuilder, DomainParticipantSecurityConfigFiles,
};

/// The files an enclave folder must hold.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// `ROS_SECURITY_STRATEGY`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// No usable enclave stops the process.
    Enforce,
    /// No usable enclave: run unsecured, with a warning.
    Permissive,
}

/// How the participant joins DDS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DdsSecurity {
    /// `ROS_SECURITY_ENABLE` is not `true`.
    Off,
    /// Security was asked for under `Permissive`, but there is no usable enclave: unsecured.
    Unsecured {
        /// Why (logged as a warning).
        reason: String,
    },
    /// Secured with this enclave.
    Enclave {
        /// The enclave's name (`/bevheight`).
        name: String,
        /// Its folder with the [`ENCLAVE_FILES`].
        dir: PathBuf,
        /// The strategy it was found under.
        strategy: Strategy,
    },
}

impl DdsSecurity {
    /// Reads the process environment; `enclave` is the `--enclave` argument, if any.
    ///
    /// # Errors
    /// Under `Enforce`: security enabled without a keystore, a missing enclave folder or file,
    /// or a malformed enclave name, each named with its fix.
    pub fn from_env(enclave: Option<&str>) -> Result<Self, String> {
        Self::resolve(enclave, &|k| std::env::var(k).ok())
    }

    /// [`DdsSecurity::from_env`] over any variable lookup (tests).
    ///
    /// # Errors
    /// As [`DdsSecurity::from_env`].
    pub fn resolve(
        enclave: Option<&str>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Self, String> {
        if env("ROS_SECURITY_ENABLE").as_deref() != Some("true") {
            return Ok(Self::Off);
        }
        let strategy = if env("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce") {
            Strategy::Enforce
        } else {
            Strategy::Permissive
        };
        let name = enclave.unwrap_or("/");
        let found = enclave_dir(name, env).and_then(|dir| {
            let missing: Vec<&str> = ENCLAVE_FILES
                .iter()
                .copied()
                .filter(|f| !dir.join(f).is_file())
                .collect();
            if missing.is_empty() {
                Ok(dir)
            } else {
                Err(format!(
                    "the enclave folder {} lacks {} (make the enclave with \
                     scripts/make_keystore.sh KEYSTORE {name})",
                    dir.display(),
                    missing.join(", ")
                ))
            }
        });
        match (found, strategy) {
            (Ok(dir), strategy) => Ok(Self::Enclave {
                name: name.to_owned(),
                dir,
                strategy,
            }),
            (Err(e), Strategy::Enforce) => Err(format!(
                "SROS2 (ROS_SECURITY_ENABLE=true, ROS_SECURITY_STRATEGY=Enforce): {e}; the node \
                 does not start unsecured under Enforce"
            )),
            (Err(e), Strategy::Permissive) => Ok(Self::Unsecured {
                reason: format!("SROS2 Permissive: {e}; running WITHOUT security"),
            }),
        }
    }

    /// One line for the start-up log and diagnostics.
    pub fn describe(&self) -> String {
        match self {
            Self::Off => "off".to_owned(),
            Self::Unsecured { .. } => "asked for, not in effect (Permissive)".to_owned(),
            Self::Enclave {
                name,
                dir,
                strategy,
            } => format!("enclave {name} ({}, {strategy:?})", dir.display()),
        }
    }
}

/// The enclave's folder: `ROS_SECURITY_ENCLAVE_OVERRIDE`, else `<keystore>/enclaves/<name>`.
fn enclave_dir(name: &str, env: &dyn Fn(&str) -> Option<String>) -> Result<PathBuf, String> {
    if !name.starts_with('/') || name.split('/').any(|p| p == "..") {
        return Err(format!(
            "--enclave {name:?} must be an absolute enclave name such as /bevheight"
        ));
    }
    let dir = if let Some(dir) = env("ROS_SECURITY_ENCLAVE_OVERRIDE").filter(|d| !d.is_empty()) {
        PathBuf::from(dir)
    } else {
        let keystore = env("ROS_SECURITY_KEYSTORE")
            .filter(|k| !k.is_empty())
            .ok_or_else(|| {
                "ROS_SECURITY_KEYSTORE is not set (export ROS_SECURITY_KEYSTORE=/path/to/keystore, \
                 made by scripts/make_keystore.sh)"
                    .to_owned()
            })?;
        Path::new(&keystore)
            .join("enclaves")
            .join(name.trim_start_matches('/'))
    };
    if dir.is_dir() {
        Ok(dir)
    } else {
        Err(format!(
            "no enclave folder {} for enclave {name}",
            dir.display()
        ))
    }
}

/// The DDS participant of a node or the player: on `domain_id`, loopback only when asked,
/// with the built-in security plugins when `security` names an enclave.
///
/// # Errors
/// The participant refused: for a secured one, the enclave's files did not validate (an
/// identity not signed by the CA, a permissions document not signed by the permissions CA,
/// an unreadable key), with RustDDS's reason.
pub fn participant(
    domain_id: u16,
    localhost_only: bool,
    security: &DdsSecurity,
) -> Result<DomainParticipant, String> {
    let mut b = DomainParticipantBuilder::new(domain_id);
    if localhost_only {
        b = b.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    if let DdsSecurity::Enclave { dir, .. } = security {
        // The ROS layout's keys are not password protected.
        b = b.builtin_security(
            DomainParticipantSecurityConfigFiles::with_ros_default_names(dir, String::new()),
        );
    }
    b.build().map_err(|e| match security {
        DdsSecurity::Enclave { dir, .. } => format!(
            "the secured DDS participant refused the enclave {}: {e:?} (remake it with \
             scripts/make_keystore.sh; the identity and permissions must be signed by the \
             keystore's CA)",
            dir.display()
        ),
        _ => format!("the DDS participant: {e:?}"),
    })
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> + use<> {
        let map: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
            .collect();
        move |k| map.get(k).cloned()
    }

    fn enclave(root: &Path, name: &str, files: &[&str]) -> PathBuf {
        let dir = root.join("enclaves").join(name.trim_start_matches('/'));
        std::fs::create_dir_all(&dir).unwrap();
        for f in files {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        dir
    }

    #[test]
    fn security_is_off_unless_enable_is_exactly_true() {
        for v in [None, Some("false"), Some("1"), Some("True")] {
            let vars: Vec<(&str, &str)> = v
                .map(|v| {
                    vec![
                        ("ROS_SECURITY_ENABLE", v),
                        ("ROS_SECURITY_STRATEGY", "Enforce"),
                    ]
                })
                .unwrap_or_default();
            assert_eq!(
                DdsSecurity::resolve(Some("/x"), &env(&vars)),
                Ok(DdsSecurity::Off),
                "{v:?}"
            );
        }
    }

    #[test]
    fn the_enclave_folder_comes_from_the_keystore_or_the_override() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().to_str().unwrap();
        let dir = enclave(tmp.path(), "/site/bevheight", &ENCLAVE_FILES);
        let e = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
            ("ROS_SECURITY_KEYSTORE", root),
        ]);
        assert_eq!(
            DdsSecurity::resolve(Some("/site/bevheight"), &e),
            Ok(DdsSecurity::Enclave {
                name: "/site/bevheight".into(),
                dir: dir.clone(),
                strategy: Strategy::Enforce
            })
        );
        let o = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", dir.to_str().unwrap()),
        ]);
        assert!(matches!(
            DdsSecurity::resolve(None, &o),
            Ok(DdsSecurity::Enclave { dir: d, strategy: Strategy::Permissive, .. }) if d == dir
        ));
    }

    #[test]
    fn enforce_refuses_what_permissive_runs_unsecured() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().to_str().unwrap();
        enclave(tmp.path(), "/partial", &ENCLAVE_FILES[..4]);
        // (extra variables, --enclave, what the error names)
        type Case<'a> = (&'a [(&'a str, &'a str)], Option<&'a str>, &'a str);
        let cases: [Case; 4] = [
            (&[], Some("/bevheight"), "ROS_SECURITY_KEYSTORE is not set"),
            (
                &[("ROS_SECURITY_KEYSTORE", root)],
                Some("/bevheight"),
                "no enclave folder",
            ),
            (
                &[("ROS_SECURITY_KEYSTORE", root)],
                Some("/partial"),
                "lacks governance.p7s, permissions.p7s",
            ),
            (
                &[("ROS_SECURITY_KEYSTORE", root)],
                Some("bevheight"),
                "must be an absolute enclave name",
            ),
        ];
        for (vars, name, needle) in cases {
            let mut all = vec![("ROS_SECURITY_ENABLE", "true")];
            all.extend_from_slice(vars);
            let permissive = DdsSecurity::resolve(name, &env(&all));
            assert!(
                matches!(&permissive, Ok(DdsSecurity::Unsecured { reason }) if reason.contains(needle)),
                "{permissive:?}"
            );
            all.push(("ROS_SECURITY_STRATEGY", "Enforce"));
            let enforce = DdsSecurity::resolve(name, &env(&all)).unwrap_err();
            assert!(
                enforce.contains(needle) && enforce.contains("Enforce"),
                "{enforce}"
            );
        }
    }
}
