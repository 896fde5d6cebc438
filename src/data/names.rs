//! A list of names in one buffer ([`Names`]): millions of sample names at a
//! few bytes each, not a `String` (24 B and an allocation) each.

use serde::Serialize;

/// Names in one buffer, in the order pushed; serialised as a list of strings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Names {
    text: String,
    /// Where each name ends in `text`.
    ends: Vec<usize>,
}

impl Names {
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// The `i`th name.
    pub fn get(&self, i: usize) -> &str {
        let start = if i == 0 { 0 } else { self.ends[i - 1] };
        &self.text[start..self.ends[i]]
    }

    pub fn iter(&self) -> impl Iterator<Item = &str> {
        let starts = std::iter::once(0).chain(self.ends.iter().copied());
        starts.zip(&self.ends).map(|(a, &b)| &self.text[a..b])
    }

    pub fn push(&mut self, name: &str) {
        self.text.push_str(name);
        self.ends.push(self.text.len());
    }
}

impl<'a> FromIterator<&'a str> for Names {
    fn from_iter<I: IntoIterator<Item = &'a str>>(names: I) -> Self {
        let mut out = Self::default();
        for name in names {
            out.push(name);
        }
        out.text.shrink_to_fit();
        out.ends.shrink_to_fit();
        out
    }
}

impl Serialize for Names {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_given_back_in_order_and_written_as_a_list() {
        let names: Names = ["s1", "", "échec", "s10"].into_iter().collect();
        assert_eq!(names.len(), 4);
        assert_eq!(names.iter().collect::<Vec<_>>(), ["s1", "", "échec", "s10"]);
        assert_eq!(
            (names.get(0), names.get(1), names.get(3)),
            ("s1", "", "s10")
        );
        assert_eq!(
            serde_json::to_string(&names).unwrap(),
            serde_json::to_string(&["s1", "", "échec", "s10"]).unwrap()
        );
        assert_eq!(serde_json::to_string(&Names::default()).unwrap(), "[]");
    }
}
