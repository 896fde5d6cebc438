//! [`Config`]'s fields as serde reads and writes them, by hand: the
//! families' sections are type-erased ([`super::sections`]), so no derive
//! can list them. Written in the field order of the struct it replaced, the
//! families' sections after `[graph]`, so configs and cards are unchanged;
//! read key by key, each absent one at its default, an unknown key an error.

use serde::{Deserialize, Serialize};

use super::{Config, families, sections};

impl Serialize for Config {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut s = serializer.serialize_struct("Config", 16)?;
        s.serialize_field("model", &self.model)?;
        s.serialize_field("seed", &self.seed)?;
        s.serialize_field("data", &self.data)?;
        s.serialize_field("graph", &self.graph)?;
        for (name, section) in self.sections.written() {
            s.serialize_field(name, section)?;
        }
        s.serialize_field("train", &self.train)?;
        s.serialize_field("augment", &self.augment)?;
        s.serialize_field("confidence", &self.confidence)?;
        if self.smoothing.is_default() {
            s.skip_field("smoothing")?;
        } else {
            s.serialize_field("smoothing", &self.smoothing)?;
        }
        match &self.camera {
            Some(camera) => s.serialize_field("camera", camera)?,
            None => s.skip_field("camera")?,
        }
        s.serialize_field("ros2", &self.ros2)?;
        s.end()
    }
}

impl<'de> Deserialize<'de> for Config {
    /// Key by key, each absent one at its default; a family's section
    /// through the family's type ([`sections::SectionSpec`]).
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Fields;
        impl<'de> serde::de::Visitor<'de> for Fields {
            type Value = Config;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a config table")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<Config, A::Error> {
                let mut c = Config::default();
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "model" => c.model = map.next_value()?,
                        "seed" => c.seed = map.next_value()?,
                        "data" => c.data = map.next_value()?,
                        "graph" => c.graph = map.next_value()?,
                        "train" => c.train = map.next_value()?,
                        "augment" => c.augment = map.next_value()?,
                        "confidence" => c.confidence = map.next_value()?,
                        "smoothing" => c.smoothing = map.next_value()?,
                        "camera" => c.camera = map.next_value()?,
                        "ros2" => c.ros2 = map.next_value()?,
                        other => match sections::Sections::spec_named(other) {
                            Some(spec) => c.sections.read(spec, &mut map)?,
                            None => {
                                return Err(serde::de::Error::unknown_field(other, known_keys()));
                            }
                        },
                    }
                }
                Ok(c)
            }
        }
        deserializer.deserialize_map(Fields)
    }
}

/// The top-level keys a config may have, for serde's unknown-key error.
fn known_keys() -> &'static [&'static str] {
    static KEYS: std::sync::LazyLock<Vec<&'static str>> = std::sync::LazyLock::new(|| {
        let mut keys = OWN_KEYS_BEFORE_SECTIONS.to_vec();
        keys.extend(families::section_specs().map(|s| s.name));
        keys.extend(OWN_KEYS_AFTER_SECTIONS);
        keys
    });
    &KEYS
}

/// The pipeline's own top-level keys, in the order a config is written:
/// these, the families' sections, then the rest.
const OWN_KEYS_BEFORE_SECTIONS: [&str; 4] = ["model", "seed", "data", "graph"];
const OWN_KEYS_AFTER_SECTIONS: [&str; 6] = [
    "train",
    "augment",
    "confidence",
    "smoothing",
    "camera",
    "ros2",
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Section names are unique and none is a key of the pipeline's own.
    #[test]
    fn every_family_section_has_a_name_of_its_own() {
        let names: Vec<&str> = families::section_specs().map(|s| s.name).collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "{names:?}");
        let pipeline = [
            OWN_KEYS_BEFORE_SECTIONS.as_slice(),
            &OWN_KEYS_AFTER_SECTIONS,
        ]
        .concat();
        assert!(names.iter().all(|n| !pipeline.contains(n)), "{names:?}");
        // Every key the writer writes is one the reader knows.
        let written = toml::Table::try_from(Config::default()).unwrap();
        assert!(
            written.keys().all(|k| known_keys().contains(&k.as_str())),
            "{:?}",
            written.keys().collect::<Vec<_>>()
        );
    }
}
