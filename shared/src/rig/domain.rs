//! The iceoryx2 domain of a rig: the config every node is built with, read from the rig's
//! iceoryx2 config file (`config/iceoryx2.toml` ships with the repository, the file
//! iceoryx2's own tools read when run from its root), its prefix separating rigs and
//! tests on one host.

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// A domain name iceoryx2 cannot take as its prefix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("domain {name:?}: not a valid iceoryx2 prefix ({reason})")]
pub struct DomainError {
    /// The name given.
    pub name: String,
    /// What iceoryx2 said.
    pub reason: String,
}

/// The rig's own iceoryx2 limits, used when no iceoryx2 config file is given: the values
/// of the shipped `config/iceoryx2.toml` (a test keeps the two equal). A service takes four
/// publishers (a process, its restarted self, a replay or driver beside the plant in
/// tests) and sixteen subscribers and listeners (the stages, the recorder, `float up`,
/// viewers, `iox2 service hz`).
pub fn rig_defaults() -> Config {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(b"float_").expect("`float_` is a valid prefix");
    let ps = &mut cfg.defaults.publish_subscribe;
    ps.max_publishers = 4;
    ps.max_subscribers = 16;
    ps.max_nodes = 24;
    let ev = &mut cfg.defaults.event;
    ev.max_listeners = 16;
    ev.max_notifiers = 16;
    ev.max_nodes = 36;
    cfg
}

/// The limits of `cfg` below the rig's own ([`rig_defaults`]), as `field: message`: with
/// fewer publishers, subscribers, listeners or nodes per service the rig's processes
/// cannot all connect (a restart, the recorder, `float up` and viewers included).
pub fn below_rig_limits(cfg: &Config) -> Vec<String> {
    let (d, c) = (rig_defaults(), cfg);
    let (dp, cp) = (&d.defaults.publish_subscribe, &c.defaults.publish_subscribe);
    let (de, ce) = (&d.defaults.event, &c.defaults.event);
    [
        (
            "publish-subscribe.max-publishers",
            cp.max_publishers,
            dp.max_publishers,
        ),
        (
            "publish-subscribe.max-subscribers",
            cp.max_subscribers,
            dp.max_subscribers,
        ),
        ("publish-subscribe.max-nodes", cp.max_nodes, dp.max_nodes),
        ("event.max-listeners", ce.max_listeners, de.max_listeners),
        ("event.max-notifiers", ce.max_notifiers, de.max_notifiers),
        ("event.max-nodes", ce.max_nodes, de.max_nodes),
    ]
    .iter()
    .filter(|(_, got, need)| got < need)
    .map(|(f, got, need)| {
        format!("defaults.{f}: at least {need}, the rig's processes need them (got {got})")
    })
    .collect()
}

/// An iceoryx2 domain: the config every node of a rig is built with. It comes from the
/// rig's iceoryx2 config file, with the rig file's `domain` as prefix when it names one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain(Config);

impl Default for Domain {
    /// [`rig_defaults`], in the domain `float_`.
    fn default() -> Self {
        Self(rig_defaults())
    }
}

impl Domain {
    /// The domain `prefix` on the config `base`.
    pub fn new(mut base: Config, prefix: &str) -> Result<Self, DomainError> {
        base.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| DomainError {
            name: prefix.to_string(),
            reason: format!("{e:?}"),
        })?;
        Ok(Self(base))
    }

    /// Parses an iceoryx2 config file's text as iceoryx2 does (a partial file takes
    /// iceoryx2's defaults for the rest); the error names the field.
    pub fn parse_config(text: &str) -> Result<Config, String> {
        toml::from_str(text).map_err(|e| crate::tomlpath::describe(text, &e))
    }

    /// The prefix (the domain's name).
    pub fn name(&self) -> String {
        self.0.global.prefix.to_string()
    }

    /// The iceoryx2 config.
    pub fn config(&self) -> &Config {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_iceoryx2_config_is_the_rigs_own_defaults() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/iceoryx2.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let shipped = Domain::parse_config(&text).unwrap();
        assert_eq!(shipped, rig_defaults());
        assert_eq!(Domain::default().name(), "float_");
    }

    #[test]
    fn a_domain_keeps_the_files_limits_and_takes_its_own_prefix() {
        let mut base = rig_defaults();
        base.defaults.publish_subscribe.max_subscribers = 3;
        let d = Domain::new(base, "ft_x").unwrap();
        assert_eq!(d.name(), "ft_x");
        assert_eq!(d.config().defaults.publish_subscribe.max_subscribers, 3);
        assert!(Domain::new(rig_defaults(), "a/b").is_err());
    }

    #[test]
    fn limits_below_the_rigs_are_named() {
        assert!(below_rig_limits(&rig_defaults()).is_empty());
        let only_prefix = Domain::parse_config("[global]\nprefix = \"x_\"\n").unwrap();
        let p = below_rig_limits(&only_prefix);
        assert!(
            p.iter()
                .any(|m| m.starts_with("defaults.publish-subscribe.max-subscribers: at least 16")),
            "{p:?}"
        );
    }

    #[test]
    fn a_bad_field_of_an_iceoryx2_config_is_named() {
        let e = Domain::parse_config("[defaults.publish-subscribe]\nmax-subscribers = \"x\"\n")
            .unwrap_err();
        assert!(e.contains("max-subscribers"), "{e}");
    }
}
