//! `abot keystore create`: a DDS Security keystore in SROS2's layout, from
//! `launch_configs/security_policy.yaml`.
//!
//! ```text
//! <keystore>/public/{ca,identity_ca,permissions_ca}.cert.pem   one CA (EC P-256) in both roles
//! <keystore>/private/ca.key.pem                                 its key (kept off the robot)
//! <keystore>/enclaves/governance.{xml,p7s}                      the domain's rules
//! <keystore>/enclaves/<enclave>/{cert.pem,key.pem,identity_ca.cert.pem,
//!     permissions_ca.cert.pem,governance.p7s,permissions.xml,permissions.p7s}
//! ```
//!
//! The documents are signed as `openssl smime -sign -text` signs them (S/MIME multipart/signed,
//! detached PKCS #7 with the signer's certificate), which DDS Security's builtin plugins of every
//! vendor read. An existing CA is reused, so enclaves can be added to a keystore later.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use openssl::asn1::{Asn1Integer, Asn1Time};
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::{BasicConstraints, KeyUsage};
use openssl::x509::{X509NameBuilder, X509};
use serde::Deserialize;

/// Years a certificate and a permissions grant are valid for.
const VALID_YEARS: u32 = 10;

/// The policy file: which topics stay open, and what each enclave may publish and subscribe.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Policy {
    pub open_topics: Vec<String>,
    pub data_protection: Protection,
    pub enclaves: BTreeMap<String, Grant>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protection {
    Encrypt,
    Sign,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grant {
    pub publish: Vec<String>,
    pub subscribe: Vec<String>,
    #[serde(default)]
    pub parameter_client: bool,
}

impl Policy {
    pub fn read(path: &Path) -> Result<Policy> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
        let policy: Policy = serde_yaml::from_str(&text).with_context(|| format!("{}", path.display()))?;
        for key in &policy.open_topics {
            dds_topic(key).with_context(|| format!("{}: open_topics", path.display()))?;
        }
        for (enclave, grant) in &policy.enclaves {
            abot_runtime::dds::enclave_path(enclave)?;
            for key in grant.publish.iter().chain(&grant.subscribe) {
                dds_topic(key).with_context(|| format!("{}: enclave {enclave}", path.display()))?;
            }
        }
        Ok(policy)
    }
}

/// A topic key of msgs/topics.yaml (or a ROS topic name, `/bench/ping`) as its DDS topic name
/// (ROS 2's `rt` prefix); `*` is every topic.
fn dds_topic(key: &str) -> Result<String> {
    if key == "*" {
        return Ok("*".into());
    }
    if key.starts_with('/') {
        return Ok(format!("rt{key}"));
    }
    abot_msgs::topics::ALL
        .iter()
        .find(|t| t.key == key)
        .map(|t| format!("rt{}", t.name))
        .ok_or_else(|| anyhow!("`{key}` is not a topic key of msgs/topics.yaml"))
}

/// The governance document: authenticated, access-controlled and protected graph topics; the
/// robot's open interface readable and writable by anyone, as it is without security.
pub fn governance_xml(policy: &Policy) -> Result<String> {
    let kind = match policy.data_protection {
        Protection::Encrypt => "ENCRYPT",
        Protection::Sign => "SIGN",
    };
    let mut rules = String::new();
    for key in &policy.open_topics {
        write!(
            rules,
            "        <topic_rule>\n          <topic_expression>{}</topic_expression>\n          \
             <enable_discovery_protection>false</enable_discovery_protection>\n          \
             <enable_liveliness_protection>false</enable_liveliness_protection>\n          \
             <enable_read_access_control>false</enable_read_access_control>\n          \
             <enable_write_access_control>false</enable_write_access_control>\n          \
             <metadata_protection_kind>NONE</metadata_protection_kind>\n          \
             <data_protection_kind>NONE</data_protection_kind>\n        </topic_rule>\n",
            dds_topic(key)?
        )?;
    }
    write!(
        rules,
        "        <topic_rule>\n          <topic_expression>*</topic_expression>\n          \
         <enable_discovery_protection>true</enable_discovery_protection>\n          \
         <enable_liveliness_protection>true</enable_liveliness_protection>\n          \
         <enable_read_access_control>true</enable_read_access_control>\n          \
         <enable_write_access_control>true</enable_write_access_control>\n          \
         <metadata_protection_kind>NONE</metadata_protection_kind>\n          \
         <data_protection_kind>{kind}</data_protection_kind>\n        </topic_rule>\n"
    )?;
    Ok(format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" \
         xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_governance.xsd\">\n  \
         <domain_access_rules>\n    <domain_rule>\n      \
         <domains><id_range><min>0</min><max>232</max></id_range></domains>\n      \
         <!-- The robot's open interface needs unauthenticated participants; they reach nothing else. -->\n      \
         <allow_unauthenticated_participants>true</allow_unauthenticated_participants>\n      \
         <enable_join_access_control>true</enable_join_access_control>\n      \
         <discovery_protection_kind>{kind}</discovery_protection_kind>\n      \
         <liveliness_protection_kind>{kind}</liveliness_protection_kind>\n      \
         <rtps_protection_kind>NONE</rtps_protection_kind>\n      \
         <topic_access_rules>\n{rules}      </topic_access_rules>\n    </domain_rule>\n  \
         </domain_access_rules>\n</dds>\n"
    ))
}

/// The permissions document of one enclave (its subject name is the certificate's, `CN=<enclave>`).
pub fn permissions_xml(enclave: &str, grant: &Grant, not_before: &str, not_after: &str) -> Result<String> {
    let mut publish = vec![
        "ros_discovery_info".to_string(),
        "rt/parameter_events".into(),
        "rt/rosout".into(),
        format!("rr{enclave}/*"),
    ];
    let mut subscribe = vec!["ros_discovery_info".to_string(), "rt/parameter_events".into(), format!("rq{enclave}/*")];
    if grant.parameter_client {
        // A tool calls any node's services, and answers its own under whatever name it runs as.
        publish.extend(["rq/*".into(), "rr/*".into()]);
        subscribe.extend(["rr/*".into(), "rq/*".into()]);
    }
    for key in &grant.publish {
        publish.push(dds_topic(key)?);
    }
    for key in &grant.subscribe {
        subscribe.push(dds_topic(key)?);
    }
    let topics =
        |list: &[String]| -> String { list.iter().map(|t| format!("            <topic>{t}</topic>\n")).collect() };
    Ok(format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" \
         xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_permissions.xsd\">\n  \
         <permissions>\n    <grant name=\"{enclave}\">\n      <subject_name>CN={enclave}</subject_name>\n      \
         <validity><not_before>{not_before}</not_before><not_after>{not_after}</not_after></validity>\n      \
         <allow_rule>\n        <domains><id_range><min>0</min><max>232</max></id_range></domains>\n        \
         <publish>\n          <topics>\n{}          </topics>\n        </publish>\n        \
         <subscribe>\n          <topics>\n{}          </topics>\n        </subscribe>\n      \
         </allow_rule>\n      <default>DENY</default>\n    </grant>\n  </permissions>\n</dds>\n",
        topics(&publish),
        topics(&subscribe)
    ))
}

fn new_key() -> Result<PKey<Private>> {
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1)?;
    Ok(PKey::from_ec_key(EcKey::generate(&group)?)?)
}

fn serial() -> Result<Asn1Integer> {
    let mut n = BigNum::new()?;
    n.rand(120, MsbOption::MAYBE_ZERO, false)?;
    Ok(n.to_asn1_integer()?)
}

/// A certificate for `common_name`, signed by `issuer` (itself when None: the CA).
fn certificate(common_name: &str, key: &PKey<Private>, issuer: Option<(&X509, &PKey<Private>)>) -> Result<X509> {
    let mut name = X509NameBuilder::new()?;
    name.append_entry_by_nid(Nid::COMMONNAME, common_name)?;
    let name = name.build();
    let mut cert = X509::builder()?;
    cert.set_version(2)?;
    let serial = serial()?;
    cert.set_serial_number(&serial)?;
    cert.set_subject_name(&name)?;
    cert.set_pubkey(key)?;
    let (not_before, not_after) = (Asn1Time::days_from_now(0)?, Asn1Time::days_from_now(365 * VALID_YEARS)?);
    cert.set_not_before(&not_before)?;
    cert.set_not_after(&not_after)?;
    match issuer {
        None => {
            cert.set_issuer_name(&name)?;
            cert.append_extension(BasicConstraints::new().critical().ca().build()?)?;
            cert.append_extension(KeyUsage::new().critical().key_cert_sign().crl_sign().digital_signature().build()?)?;
            cert.sign(key, MessageDigest::sha256())?;
        }
        Some((ca, ca_key)) => {
            cert.set_issuer_name(ca.subject_name())?;
            cert.append_extension(BasicConstraints::new().critical().build()?)?;
            cert.append_extension(KeyUsage::new().critical().digital_signature().key_agreement().build()?)?;
            cert.sign(ca_key, MessageDigest::sha256())?;
        }
    }
    Ok(cert.build())
}

/// `document` signed by the CA as S/MIME (`openssl smime -sign -text`).
pub fn sign(document: &str, ca: &X509, ca_key: &PKey<Private>) -> Result<Vec<u8>> {
    let flags = Pkcs7Flags::DETACHED | Pkcs7Flags::TEXT;
    let no_more_certs: Stack<X509> = Stack::new()?;
    let signed = Pkcs7::sign(ca, ca_key, &no_more_certs, document.as_bytes(), flags)?;
    Ok(signed.to_smime(document.as_bytes(), flags)?)
}

fn write(path: &Path, bytes: &[u8], secret: bool) -> Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true).mode(if secret { 0o600 } else { 0o644 });
    let mut file = options.open(path).with_context(|| format!("{}", path.display()))?;
    std::io::Write::write_all(&mut file, bytes).with_context(|| format!("{}", path.display()))
}

/// The CA of `keystore`, made if it has none.
fn certificate_authority(keystore: &Path) -> Result<(X509, PKey<Private>)> {
    let public = keystore.join("public");
    let private = keystore.join("private");
    let (cert_path, key_path) = (public.join("ca.cert.pem"), private.join("ca.key.pem"));
    if cert_path.is_file() && key_path.is_file() {
        let ca = X509::from_pem(&std::fs::read(&cert_path)?).with_context(|| format!("{}", cert_path.display()))?;
        let key = PKey::private_key_from_pem(&std::fs::read(&key_path)?)
            .with_context(|| format!("{}", key_path.display()))?;
        return Ok((ca, key));
    }
    std::fs::create_dir_all(&public)?;
    std::fs::create_dir_all(&private)?;
    std::fs::set_permissions(&private, std::os::unix::fs::PermissionsExt::from_mode(0o700))?;
    let key = new_key()?;
    let ca = certificate("abot keystore CA", &key, None)?;
    write(&key_path, &key.private_key_to_pem_pkcs8()?, true)?;
    for name in ["ca.cert.pem", "identity_ca.cert.pem", "permissions_ca.cert.pem"] {
        write(&public.join(name), &ca.to_pem()?, false)?;
    }
    Ok((ca, key))
}

/// Makes (or completes) the keystore at `keystore` for every enclave of the policy at `policy`.
pub fn create(keystore: &Path, policy_path: &Path) -> Result<()> {
    let policy = Policy::read(policy_path)?;
    if policy.enclaves.is_empty() {
        bail!("{}: no enclaves", policy_path.display());
    }
    write_keystore(keystore, &policy)?;
    println!(
        "keystore {}: {} enclaves ({}), {} open topics, data protection {:?}",
        keystore.display(),
        policy.enclaves.len(),
        policy.enclaves.keys().cloned().collect::<Vec<_>>().join(", "),
        policy.open_topics.len(),
        policy.data_protection
    );
    Ok(())
}

/// [`create`] for a policy in hand.
pub fn write_keystore(keystore: &Path, policy: &Policy) -> Result<()> {
    let (ca, ca_key) = certificate_authority(keystore)?;
    let enclaves = keystore.join("enclaves");
    std::fs::create_dir_all(&enclaves)?;
    let governance = governance_xml(policy)?;
    let governance_p7s = sign(&governance, &ca, &ca_key)?;
    write(&enclaves.join("governance.xml"), governance.as_bytes(), false)?;
    write(&enclaves.join("governance.p7s"), &governance_p7s, false)?;
    let now = chrono::Utc::now();
    let not_before = (now - chrono::Duration::days(1)).format("%Y-%m-%dT%H:%M:%S").to_string();
    let not_after = (now + chrono::Duration::days(365 * VALID_YEARS as i64)).format("%Y-%m-%dT%H:%M:%S").to_string();
    for (enclave, grant) in &policy.enclaves {
        let dir: PathBuf = enclaves.join(abot_runtime::dds::enclave_path(enclave)?);
        std::fs::create_dir_all(&dir)?;
        let key = new_key()?;
        let cert = certificate(enclave, &key, Some((&ca, &ca_key)))?;
        write(&dir.join("key.pem"), &key.private_key_to_pem_pkcs8()?, true)?;
        write(&dir.join("cert.pem"), &cert.to_pem()?, false)?;
        write(&dir.join("identity_ca.cert.pem"), &ca.to_pem()?, false)?;
        write(&dir.join("permissions_ca.cert.pem"), &ca.to_pem()?, false)?;
        write(&dir.join("governance.p7s"), &governance_p7s, false)?;
        let permissions = permissions_xml(enclave, grant, &not_before, &not_after)?;
        write(&dir.join("permissions.xml"), permissions.as_bytes(), false)?;
        write(&dir.join("permissions.p7s"), &sign(&permissions, &ca, &ca_key)?, false)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy() -> Policy {
        Policy::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch_configs/security_policy.yaml")).unwrap()
    }

    #[test]
    fn every_rust_node_of_every_shipped_launch_config_has_an_enclave() {
        let policy = policy();
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch_configs");
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            if path.extension().is_none_or(|e| e != "yaml") || !text.lines().any(|l| l.starts_with("nodes:")) {
                continue;
            }
            let config = crate::launch::LaunchConfig::load(&path).unwrap();
            // The Python sim stands in for the robot, which holds no identity.
            for node in config.nodes.iter().filter(|n| n.exec[0] != "python") {
                let enclave = format!("/{}", node.name);
                assert!(policy.enclaves.contains_key(&enclave), "{}: no enclave {enclave}", path.display());
            }
        }
    }

    #[test]
    fn the_governance_leaves_only_the_robot_interface_open_and_the_operator_cannot_write_joints() {
        let policy = policy();
        let governance = governance_xml(&policy).unwrap();
        let open = governance.find("<topic_expression>rt/tutu/lowstate</topic_expression>").unwrap();
        let rest = governance.find("<topic_expression>*</topic_expression>").unwrap();
        assert!(open < rest, "the open rules must come before the catch-all (first match wins)");
        assert!(governance[rest..].contains("<data_protection_kind>ENCRYPT</data_protection_kind>"));
        assert!(governance[rest..].contains("<enable_write_access_control>true</enable_write_access_control>"));
        for protected in ["rt/cmd_vel", "rt/estop", "rt/arbiter/command", "rt/motor_bridge/lowstate"] {
            assert!(!governance.contains(&format!(">{protected}<")), "{protected} has a rule of its own");
        }
        let operator = &policy.enclaves["/operator"];
        let permissions = permissions_xml("/operator", operator, "2026-01-01T00:00:00", "2036-01-01T00:00:00").unwrap();
        let publish = &permissions[permissions.find("<publish>").unwrap()..permissions.find("</publish>").unwrap()];
        assert!(publish.contains("<topic>rt/cmd_vel</topic>") && publish.contains("<topic>rt/estop</topic>"));
        assert!(
            !publish.contains("joint_targets") && !publish.contains("arbiter/command") && !publish.contains("lowcmd")
        );
        assert!(permissions.contains("<subject_name>CN=/operator</subject_name>"));
    }

    #[test]
    fn a_policy_naming_an_unknown_topic_or_a_bad_enclave_is_refused() {
        let dir = std::env::temp_dir().join(format!("abot-policy-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (text, expect) in [
            ("open_topics: [nope]\ndata_protection: encrypt\nenclaves: {}\n", "`nope`"),
            (
                "open_topics: []\ndata_protection: encrypt\nenclaves: {motor_bridge: {publish: [], subscribe: []}}\n",
                "enclave",
            ),
        ] {
            let path = dir.join("policy.yaml");
            std::fs::write(&path, text).unwrap();
            let error = format!("{:#}", Policy::read(&path).unwrap_err());
            assert!(error.contains(expect), "{error}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
