//! `model = "…"`: which family a run trains, by the name of one of the
//! installed families ([`super::families`]).

use serde::{Deserialize, Serialize};

/// Which network a run trains: the name of one installed family
/// (`model = "ecc"`), checked against their list
/// when a config or a card is read, so that a new family needs no variant
/// here. It reads, writes and prints as the enum it replaced did (serde's
/// unit variants, `Debug` as `GcnGru`), so configs, cards and messages are
/// unchanged.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct ModelKind(&'static str);

impl ModelKind {
    /// The kind of the family that calls itself `name`, if there is one.
    pub fn named(name: &str) -> Option<Self> {
        super::families::installed()
            .iter()
            .map(|f| f.name)
            .find(|n| *n == name)
            .map(ModelKind)
    }

    /// The kind of a family, by its own name (no check: the family is the list's).
    pub(crate) const fn of_family(name: &'static str) -> Self {
        ModelKind(name)
    }

    /// What the pipeline knows of the family, without loading it.
    pub fn info(self) -> &'static super::FamilyInfo {
        super::families::named(self.0).expect("a model kind names an installed family")
    }

    /// As configs and cards write it: `ecc`, `gcn-gru`, …
    pub fn name(self) -> &'static str {
        self.0
    }

    /// Every family's name, in the order of the installed list:
    /// serde's list of variants, which its error names.
    fn names() -> &'static [&'static str] {
        static NAMES: std::sync::LazyLock<Vec<&'static str>> = std::sync::LazyLock::new(|| {
            super::families::installed()
                .iter()
                .map(|f| f.name)
                .collect()
        });
        &NAMES
    }
}

impl std::fmt::Debug for ModelKind {
    /// `GcnGru` for `gcn-gru`, as the enum's derived `Debug` printed it
    /// (`hoi ablate`'s refusal shows it).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for word in self.0.split('-') {
            let mut chars = word.chars();
            if let Some(first) = chars.next() {
                write!(f, "{}{}", first.to_ascii_uppercase(), chars.as_str())?;
            }
        }
        Ok(())
    }
}

impl Serialize for ModelKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let index = Self::names().iter().position(|n| *n == self.0);
        serializer.serialize_unit_variant("ModelKind", index.unwrap_or(0) as u32, self.0)
    }
}

impl<'de> Deserialize<'de> for ModelKind {
    /// As serde derives it for a unit-only enum, so that every format reads
    /// the same values and words its errors the same way (`unknown variant
    /// `x`, expected one of `ecc`, `gcn-gru`, `gat``).
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::{self, EnumAccess, VariantAccess};

        struct Name(ModelKind);
        impl<'de> Deserialize<'de> for Name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct V;
                impl de::Visitor<'_> for V {
                    type Value = Name;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str("variant identifier")
                    }
                    fn visit_str<E: de::Error>(self, v: &str) -> Result<Name, E> {
                        ModelKind::named(v)
                            .map(Name)
                            .ok_or_else(|| E::unknown_variant(v, ModelKind::names()))
                    }
                }
                d.deserialize_identifier(V)
            }
        }

        struct Kind;
        impl<'de> de::Visitor<'de> for Kind {
            type Value = ModelKind;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("enum ModelKind")
            }
            fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<ModelKind, A::Error> {
                let (Name(kind), variant) = data.variant::<Name>()?;
                variant.unit_variant()?;
                Ok(kind)
            }
        }
        deserializer.deserialize_enum("ModelKind", Self::names(), Kind)
    }
}

/// The first family of the list (ECC, the homecare seed's network), where
/// a config names none.
pub(super) fn default_model() -> ModelKind {
    let first = super::families::installed().first();
    ModelKind(first.expect("at least one family is installed").name)
}
