//! The model families' sections of a config (`[ecc]`, `[sequence]` +
//! `[gcn]` + `[temporal]`, `[gat]`), held without this module naming any
//! model: each family lists its sections as [`SectionSpec`]s
//! ([`super::FamilyInfo::sections`]), and reads its own back, typed,
//! with [`super::Config::section`].
//!
//! Why type-erased and not one field per model: a new model then adds its
//! section in its own folder, and `Config`, its `Default`, its reader and
//! writer stay as they are. The price is a lookup by type (a handful of
//! entries) where a field access was.

use std::any::{Any, TypeId};
use std::fmt;

use serde::de::{DeserializeOwned, DeserializeSeed, IgnoredAny, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

/// A section's value: any config type that reads, writes, compares and
/// has defaults.
pub trait Section: erased_serde::Serialize + Any + Send + Sync + fmt::Debug {
    fn clone_box(&self) -> Box<dyn Section>;
    fn same_as(&self, other: &dyn Section) -> bool;
    fn is_default(&self) -> bool;
    fn as_any(&self) -> &dyn Any;
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

impl<T> Section for T
where
    T: Serialize + Clone + PartialEq + Default + fmt::Debug + Send + Sync + 'static,
{
    fn clone_box(&self) -> Box<dyn Section> {
        Box::new(self.clone())
    }
    fn same_as(&self, other: &dyn Section) -> bool {
        other.as_any().downcast_ref::<T>() == Some(self)
    }
    fn is_default(&self) -> bool {
        *self == T::default()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

erased_serde::serialize_trait_object!(Section);

/// One section of a family's config: its name, its keys' rules, and how
/// to read it, typed, from a config file (keeping TOML's line numbers in
/// errors) or from a card.
pub struct SectionSpec {
    /// The table's name: `[ecc]`.
    pub name: &'static str,
    /// Left out of a written config while it is the default, so that
    /// configs and cards written before the section existed stay as they
    /// were (`[gat]`).
    pub omit_default: bool,
    /// Keys of the section whose range starts at 1 (a negative value is
    /// then "expected a whole number of at least 1").
    pub counts: &'static [&'static str],
    type_id: fn() -> TypeId,
    default: fn() -> Box<dyn Section>,
    from_text: FromText,
    from_erased: FromErased,
}

/// Reads `[name]` of a TOML document, if it has one.
type FromText = fn(&str, &'static str) -> Result<Option<Box<dyn Section>>, toml::de::Error>;
/// Reads a section's value from a deserializer of any format.
type FromErased =
    fn(&mut dyn erased_serde::Deserializer<'_>) -> Result<Box<dyn Section>, erased_serde::Error>;

impl SectionSpec {
    /// The section `[name]`, read as a `T`.
    pub const fn of<T>(name: &'static str) -> Self
    where
        T: Section + Default + DeserializeOwned,
    {
        Self {
            name,
            omit_default: false,
            counts: &[],
            type_id: TypeId::of::<T>,
            default: default_of::<T>,
            from_text: from_text::<T>,
            from_erased: from_erased::<T>,
        }
    }

    /// The same, left out of a written config while it is the default.
    pub const fn omitted_while_default(mut self) -> Self {
        self.omit_default = true;
        self
    }

    /// The same, with these keys (full names, `ecc.embedding_dim`) counting from 1.
    pub const fn counting_from_one(mut self, keys: &'static [&'static str]) -> Self {
        self.counts = keys;
        self
    }
}

fn default_of<T: Section + Default>() -> Box<dyn Section> {
    Box::new(T::default())
}

fn from_erased<T: Section + DeserializeOwned>(
    d: &mut dyn erased_serde::Deserializer<'_>,
) -> Result<Box<dyn Section>, erased_serde::Error> {
    erased_serde::deserialize::<T>(d).map(|t| Box::new(t) as _)
}

/// The `[name]` table of a TOML document as a `T`, if the document has one:
/// read from the document itself, so that an error points at its line.
fn from_text<T: Section + DeserializeOwned>(
    text: &str,
    name: &'static str,
) -> Result<Option<Box<dyn Section>>, toml::de::Error> {
    let found: Option<T> = Pick::<T>::new(name).deserialize(toml::Deserializer::parse(text)?)?;
    Ok(found.map(|t| Box::new(t) as _))
}

/// Deserialises the one entry `name` of a map as a `T`, skipping the others.
struct Pick<T> {
    name: &'static str,
    wanted: std::marker::PhantomData<T>,
}

impl<T> Pick<T> {
    fn new(name: &'static str) -> Self {
        Self {
            name,
            wanted: std::marker::PhantomData,
        }
    }
}

impl<'de, T: Deserialize<'de>> DeserializeSeed<'de> for Pick<T> {
    type Value = Option<T>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Option<T>, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de, T: Deserialize<'de>> Visitor<'de> for Pick<T> {
    type Value = Option<T>;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a table of sections")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Option<T>, A::Error> {
        let mut found = None;
        while let Some(key) = map.next_key::<String>()? {
            if key == self.name {
                found = Some(map.next_value::<T>()?);
            } else {
                map.next_value::<IgnoredAny>()?;
            }
        }
        Ok(found)
    }
}

/// The sections of one config, one value per installed family's spec.
pub(crate) struct Sections(Vec<(&'static SectionSpec, Box<dyn Section>)>);

impl Sections {
    /// Every section at its defaults.
    pub(super) fn defaults() -> Self {
        Self(
            super::families::section_specs()
                .map(|s| (s, (s.default)()))
                .collect(),
        )
    }

    /// The sections of a TOML document, each at its defaults where the
    /// document leaves it out. An error has the span of the value at fault.
    pub(super) fn from_text(text: &str) -> Result<Self, toml::de::Error> {
        let mut sections = Vec::new();
        for spec in super::families::section_specs() {
            let value = (spec.from_text)(text, spec.name)?.unwrap_or_else(|| (spec.default)());
            sections.push((spec, value));
        }
        Ok(Self(sections))
    }

    /// The spec of the section named `name`, if a family has one.
    pub(super) fn spec_named(name: &str) -> Option<&'static SectionSpec> {
        super::families::section_specs().find(|s| s.name == name)
    }

    /// Reads the section of `spec` from a deserializer (a card's value),
    /// in place of its default.
    pub(super) fn read<'de, A: MapAccess<'de>>(
        &mut self,
        spec: &'static SectionSpec,
        map: &mut A,
    ) -> Result<(), A::Error> {
        let value = map.next_value_seed(Erased(spec))?;
        // By name: a spec is a `const`'s element, whose address Rust does
        // not promise to be one.
        if let Some(slot) = self.0.iter_mut().find(|(s, _)| s.name == spec.name) {
            slot.1 = value;
        }
        Ok(())
    }

    /// What a writer writes: each section with its name, those left out
    /// while at their defaults left out.
    pub(super) fn written(&self) -> impl Iterator<Item = (&'static str, &dyn Section)> {
        self.0
            .iter()
            .filter(|(spec, value)| !(spec.omit_default && value.is_default()))
            .map(|(spec, value)| (spec.name, &**value))
    }

    pub(super) fn get<T: 'static>(&self) -> Option<&T> {
        self.0
            .iter()
            .find(|(spec, _)| (spec.type_id)() == TypeId::of::<T>())
            .and_then(|(_, value)| value.as_any().downcast_ref::<T>())
    }

    pub(super) fn get_mut<T: 'static>(&mut self) -> Option<&mut T> {
        self.0
            .iter_mut()
            .find(|(spec, _)| (spec.type_id)() == TypeId::of::<T>())
            .and_then(|(_, value)| value.as_any_mut().downcast_mut::<T>())
    }
}

/// A section read through a deserializer of any format (a card's JSON).
struct Erased(&'static SectionSpec);

impl<'de> DeserializeSeed<'de> for Erased {
    type Value = Box<dyn Section>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        let mut erased = <dyn erased_serde::Deserializer>::erase(d);
        (self.0.from_erased)(&mut erased).map_err(serde::de::Error::custom)
    }
}

impl Clone for Sections {
    fn clone(&self) -> Self {
        Self(self.0.iter().map(|(s, v)| (*s, v.clone_box())).collect())
    }
}

impl PartialEq for Sections {
    fn eq(&self, other: &Self) -> bool {
        self.0.len() == other.0.len()
            && self
                .0
                .iter()
                .zip(&other.0)
                .all(|((a, x), (b, y))| a.name == b.name && x.same_as(&**y))
    }
}

impl fmt::Debug for Sections {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_map()
            .entries(self.0.iter().map(|(s, v)| (s.name, v)))
            .finish()
    }
}
