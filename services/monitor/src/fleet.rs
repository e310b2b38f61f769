//! Identities for remote access, generated where they are installed (none is shipped): one
//! zenoh user per vehicle, which the router's access control confines to the vehicle's own
//! keys (`av/<vehicle>/**`), `monitor` (watches every vehicle) and `operator` (also
//! instructs). Passwords are 24 random bytes from the kernel, in hex; every file written
//! holds a secret and is readable by its owner only (0600). Running it again keeps the
//! passwords already in the users file.
//!
//! - [`generate_router`]: on the router's machine, from the shipped templates: `users.txt`,
//!   `router.json5` with the fleet's access control, one `bridge-to-router-<vehicle>.json5`
//!   per vehicle (copy it to that vehicle) and `monitor-remote.json5`/`operator-remote.json5`.
//! - [`generate_local`]: on a vehicle, for monitors on its own network: `users.txt` and
//!   `bridge-acl.json5`.

use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

pub const MONITOR: &str = "monitor";
pub const OPERATOR: &str = "operator";

#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("template {path}: {detail}")]
    Template { path: PathBuf, detail: String },
    #[error(
        "vehicle name {0:?}: 1 to 32 ASCII letters, digits, '_' or '-' (it is a key segment), and not monitor, operator or router"
    )]
    BadName(String),
    #[error("{path}, line {line}: not user:password")]
    BadUsers { path: PathBuf, line: usize },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FleetError + '_ {
    move |source| FleetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A fresh password: 24 bytes from the kernel's random source, in hex.
pub fn password() -> Result<String, FleetError> {
    random_hex(24)
}

/// `n` bytes from the kernel's random source, in hex.
pub fn random_hex(n: usize) -> Result<String, FleetError> {
    let path = Path::new("/dev/urandom");
    let mut bytes = vec![0u8; n];
    std::io::Read::read_exact(
        &mut std::fs::File::open(path).map_err(io(path))?,
        &mut bytes,
    )
    .map_err(io(path))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

fn check_name(name: &str) -> Result<(), FleetError> {
    let ok = !name.is_empty()
        && name.len() <= 32
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && ![MONITOR, OPERATOR, "router"].contains(&name);
    if ok {
        Ok(())
    } else {
        Err(FleetError::BadName(name.to_string()))
    }
}

/// `user:password` lines; a missing file is an empty one.
pub fn read_users(path: &Path) -> Result<BTreeMap<String, String>, FleetError> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeMap::new()),
        Err(e) => return Err(io(path)(e)),
    };
    let mut users = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let (user, password) = line
            .split_once(':')
            .filter(|(u, p)| !u.is_empty() && !p.is_empty())
            .ok_or_else(|| FleetError::BadUsers {
                path: path.to_path_buf(),
                line: n + 1,
            })?;
        users.insert(user.to_string(), password.to_string());
    }
    Ok(users)
}

/// Writes `text` to `path`, readable by its owner only (also when it existed).
fn write_secret(path: &Path, text: &str) -> Result<(), FleetError> {
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .map_err(io(path))?;
    file.set_permissions(std::fs::Permissions::from_mode(0o600))
        .map_err(io(path))?;
    file.write_all(text.as_bytes()).map_err(io(path))
}

fn template(dir: &Path, name: &str) -> Result<Value, FleetError> {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    json5::from_str(&text).map_err(|e| FleetError::Template {
        path,
        detail: e.to_string(),
    })
}

/// A template with `transport.auth.usrpwd` set to `user` and `password`.
fn with_login(mut config: Value, user: &str, password: &str) -> Value {
    config["transport"]["auth"]["usrpwd"]["user"] = json!(user);
    config["transport"]["auth"]["usrpwd"]["password"] = json!(password);
    config
}

fn write_config(path: &Path, what: &str, config: &Value) -> Result<(), FleetError> {
    let text = serde_json::to_string_pretty(config).map_err(|e| FleetError::Template {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    write_secret(
        path,
        &format!(
            "// {what}\n// Generated by `actor-reasoner credentials`: it holds a password.\n{text}\n"
        ),
    )
}

/// Passwords for `names`, kept from `users` where known, generated where not.
fn ensure_users(users: &mut BTreeMap<String, String>, names: &[&str]) -> Result<(), FleetError> {
    for name in names {
        if !users.contains_key(*name) {
            users.insert((*name).to_string(), password()?);
        }
    }
    Ok(())
}

fn write_users(path: &Path, users: &BTreeMap<String, String>) -> Result<(), FleetError> {
    let text: String = users.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
    write_secret(path, &text)
}

/// The router's access control for `vehicles`: each vehicle publishes and hears instructions
/// on its own keys only; monitors subscribe; operators also instruct.
pub fn router_access_control(vehicles: &[String]) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for v in vehicles {
        let own = format!("av/{v}/**");
        let instructions = format!("av/{v}/instruction/remote");
        let rule = |id: &str, flow: &str, message: &str, key: &str| {
            json!({ "id": format!("{v}-{id}"), "permission": "allow", "flows": [flow],
                    "messages": [message], "key_exprs": [key] })
        };
        rules.push(rule("publishes", "ingress", "put", &own));
        rules.push(rule(
            "sees-subscribers",
            "egress",
            "declare_subscriber",
            &own,
        ));
        rules.push(rule(
            "hears-instructions",
            "ingress",
            "declare_subscriber",
            &instructions,
        ));
        rules.push(rule(
            "receives-instructions",
            "egress",
            "put",
            &instructions,
        ));
        subjects.push(json!({ "id": format!("vehicle-{v}"), "usernames": [v] }));
        let own_rules = [
            "publishes",
            "sees-subscribers",
            "hears-instructions",
            "receives-instructions",
        ]
        .map(|r| format!("{v}-{r}"));
        policies.push(json!({ "rules": own_rules, "subjects": [format!("vehicle-{v}")] }));
    }
    let rule = |id: &str, flow: &str, message: &str, key: &str| {
        json!({ "id": id, "permission": "allow", "flows": [flow], "messages": [message],
                "key_exprs": [key] })
    };
    rules.push(rule("subscribe", "ingress", "declare_subscriber", "av/**"));
    rules.push(rule("receive", "egress", "put", "av/**"));
    rules.push(rule(
        "instruct",
        "ingress",
        "put",
        "av/*/instruction/remote",
    ));
    subjects.push(json!({ "id": "monitors", "usernames": [MONITOR] }));
    subjects.push(json!({ "id": "operators", "usernames": [OPERATOR] }));
    policies
        .push(json!({ "rules": ["subscribe", "receive"], "subjects": ["monitors", "operators"] }));
    policies.push(json!({ "rules": ["instruct"], "subjects": ["operators"] }));
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The router's files for `vehicles` in `out`, from the templates in `templates`
/// (deploy/zenoh): what was written.
pub fn generate_router(
    templates: &Path,
    vehicles: &[String],
    out: &Path,
) -> Result<Vec<PathBuf>, FleetError> {
    for v in vehicles {
        check_name(v)?;
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    let users_path = out.join("users.txt");
    let mut users = read_users(&users_path)?;
    let names: Vec<&str> = vehicles
        .iter()
        .map(String::as_str)
        .chain([MONITOR, OPERATOR])
        .collect();
    ensure_users(&mut users, &names)?;
    write_users(&users_path, &users)?;
    let mut written = vec![users_path.clone()];

    let mut router = with_login(template(templates, "router.json5")?, "router", &password()?);
    router["transport"]["auth"]["usrpwd"]["dictionary_file"] =
        json!(users_path.display().to_string());
    router["access_control"] = router_access_control(vehicles);
    let path = out.join("router.json5");
    write_config(&path, "The router, for the fleet's vehicles", &router)?;
    written.push(path);

    let bridge = template(templates, "bridge-to-router.json5")?;
    for v in vehicles {
        let path = out.join(format!("bridge-to-router-{v}.json5"));
        let config = with_login(bridge.clone(), v, &users[v.as_str()]);
        write_config(
            &path,
            &format!("Vehicle {v}'s bridge to the router"),
            &config,
        )?;
        written.push(path);
    }
    let monitor = template(templates, "monitor-remote.json5")?;
    for who in [MONITOR, OPERATOR] {
        let path = out.join(format!("{who}-remote.json5"));
        let config = with_login(monitor.clone(), who, &users[who]);
        write_config(
            &path,
            &format!("A remote {who}, through the router"),
            &config,
        )?;
        written.push(path);
    }
    Ok(written)
}

/// A vehicle's files for monitors on its own network, in `out`: `users.txt` (monitor and
/// operator) and `bridge-acl.json5` reading it.
pub fn generate_local(templates: &Path, out: &Path) -> Result<Vec<PathBuf>, FleetError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let users_path = out.join("users.txt");
    let mut users = read_users(&users_path)?;
    ensure_users(&mut users, &[MONITOR, OPERATOR])?;
    write_users(&users_path, &users)?;
    let mut acl = with_login(
        template(templates, "bridge-acl.json5")?,
        "vehicle",
        &password()?,
    );
    acl["transport"]["auth"]["usrpwd"]["dictionary_file"] = json!(users_path.display().to_string());
    let path = out.join("bridge-acl.json5");
    write_config(
        &path,
        "The bridge, for monitors on the vehicle's network",
        &acl,
    )?;
    Ok(vec![users_path, path])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn templates() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/zenoh")
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ar-fleet-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn every_vehicle_gets_its_own_login_and_keys_and_every_file_is_private() {
        let out = scratch("router");
        let vehicles = vec!["car1".to_string(), "car2".to_string()];
        let written = generate_router(&templates(), &vehicles, &out).expect("generated");
        for path in &written {
            let mode = std::fs::metadata(path)
                .expect("written")
                .permissions()
                .mode();
            assert_eq!(mode & 0o777, 0o600, "{}", path.display());
        }
        let users = read_users(&out.join("users.txt")).expect("users");
        assert_eq!(users.len(), 4);
        assert_ne!(users["car1"], users["car2"]);
        assert!(users.values().all(|p| p.len() == 48));
        let router: Value =
            json5::from_str(&std::fs::read_to_string(out.join("router.json5")).expect("router"))
                .expect("json5");
        let keys: Vec<&str> = router["access_control"]["rules"]
            .as_array()
            .expect("rules")
            .iter()
            .filter(|r| r["id"].as_str().is_some_and(|id| id.starts_with("car1-")))
            .flat_map(|r| r["key_exprs"].as_array().into_iter().flatten())
            .filter_map(Value::as_str)
            .collect();
        assert!(keys.iter().all(|k| k.starts_with("av/car1/")), "{keys:?}");
        let bridge: Value = json5::from_str(
            &std::fs::read_to_string(out.join("bridge-to-router-car2.json5")).expect("bridge"),
        )
        .expect("json5");
        assert_eq!(bridge["transport"]["auth"]["usrpwd"]["user"], "car2");
        assert_eq!(
            bridge["transport"]["auth"]["usrpwd"]["password"],
            users["car2"].as_str()
        );
        // Again: the passwords stay.
        generate_router(&templates(), &vehicles, &out).expect("again");
        assert_eq!(read_users(&out.join("users.txt")).expect("users"), users);
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn names_that_are_not_key_segments_or_are_taken_are_refused() {
        let out = scratch("names");
        for bad in ["", "a/b", "car*", "monitor", "x".repeat(33).as_str()] {
            assert!(matches!(
                generate_router(&templates(), &[bad.to_string()], &out),
                Err(FleetError::BadName(_))
            ));
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn no_shipped_file_holds_a_password() {
        for name in [
            "router.json5",
            "bridge-to-router.json5",
            "bridge-acl.json5",
            "monitor-remote.json5",
            "monitor-local.json5",
        ] {
            let config = template(&templates(), name).expect("template");
            let password = &config["transport"]["auth"]["usrpwd"]["password"];
            assert!(
                password.is_null() || password == "",
                "{name} ships a password: {password}"
            );
        }
        assert!(!templates().join("users.txt.example").exists());
    }
}
