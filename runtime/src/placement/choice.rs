//! A configuration value the placement may choose: `"auto"`, a number set by hand, or
//! `"none"` (for a cpu: not pinned; for a priority: SCHED_OTHER).

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A cpu or priority setting: chosen at launch ([`crate::placement`]), set, or none.
/// Written `"auto"`, the number, or `"none"` (TOML has no null; JSON's null reads as
/// `"none"`, so a configuration written before this type existed reads the same).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Choice<T> {
    /// The launcher chooses.
    #[default]
    Auto,
    /// Set by hand.
    Fixed(T),
    /// None: not pinned, or SCHED_OTHER.
    Off,
}

impl<T: Copy> Choice<T> {
    /// The value set by hand, if any.
    pub fn fixed(&self) -> Option<T> {
        match self {
            Choice::Fixed(v) => Some(*v),
            _ => None,
        }
    }

    /// Whether the launcher chooses.
    pub fn is_auto(&self) -> bool {
        matches!(self, Choice::Auto)
    }

    /// What a [`crate::graph::TaskSpec`] holds: the value set by hand, and whether the
    /// launcher chooses (`cpu`/`auto_cpu`, `priority`/`auto_priority`).
    pub fn split(&self) -> (Option<T>, bool) {
        (self.fixed(), self.is_auto())
    }
}

impl<T: std::fmt::Display> std::fmt::Display for Choice<T> {
    /// `auto`, the number, or `none`, as a configuration writes it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Choice::Auto => f.write_str("auto"),
            Choice::Fixed(v) => v.fmt(f),
            Choice::Off => f.write_str("none"),
        }
    }
}

impl<T> From<Option<T>> for Choice<T> {
    fn from(v: Option<T>) -> Self {
        v.map_or(Choice::Off, Choice::Fixed)
    }
}

impl<T: Serialize> Serialize for Choice<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Choice::Auto => s.serialize_str("auto"),
            Choice::Off => s.serialize_str("none"),
            Choice::Fixed(v) => v.serialize(s),
        }
    }
}

impl<'de, T: TryFrom<i64> + TryFrom<u64>> Deserialize<'de> for Choice<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::{Error, Unexpected, Visitor};
        struct V<T>(core::marker::PhantomData<T>);
        impl<'de, T: TryFrom<i64> + TryFrom<u64>> Visitor<'de> for V<T> {
            type Value = Choice<T>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an integer, \"auto\" or \"none\"")
            }
            fn visit_u64<E: Error>(self, v: u64) -> Result<Self::Value, E> {
                T::try_from(v)
                    .map(Choice::Fixed)
                    .map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
            }
            fn visit_i64<E: Error>(self, v: i64) -> Result<Self::Value, E> {
                T::try_from(v)
                    .map(Choice::Fixed)
                    .map_err(|_| E::invalid_value(Unexpected::Signed(v), &self))
            }
            fn visit_str<E: Error>(self, v: &str) -> Result<Self::Value, E> {
                match v {
                    "auto" => Ok(Choice::Auto),
                    "none" => Ok(Choice::Off),
                    _ => Err(E::invalid_value(Unexpected::Str(v), &self)),
                }
            }
            fn visit_none<E: Error>(self) -> Result<Self::Value, E> {
                Ok(Choice::Off)
            }
            fn visit_unit<E: Error>(self) -> Result<Self::Value, E> {
                Ok(Choice::Off)
            }
            fn visit_some<D2: Deserializer<'de>>(self, d: D2) -> Result<Self::Value, D2::Error> {
                d.deserialize_any(self)
            }
        }
        d.deserialize_any(V(core::marker::PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct T {
        cpu: Choice<usize>,
        priority: Choice<i32>,
    }

    #[test]
    fn auto_a_number_or_none_read_and_write_back_in_toml_and_json() {
        for (text, want) in [
            (
                "cpu = \"auto\"\npriority = 80\n",
                (Choice::Auto, Choice::Fixed(80)),
            ),
            (
                "cpu = 1\npriority = \"none\"\n",
                (Choice::Fixed(1), Choice::Off),
            ),
        ] {
            let t: T = toml::from_str(text).unwrap();
            assert_eq!((t.cpu, t.priority), want);
            assert_eq!(
                toml::from_str::<T>(&toml::to_string(&t).unwrap()).unwrap(),
                t
            );
            let json = serde_json::to_string(&t).unwrap();
            assert_eq!(serde_json::from_str::<T>(&json).unwrap(), t);
        }
        // JSON's null (a configuration written before): none.
        let t: T = serde_json::from_str(r#"{"cpu": null, "priority": 3}"#).unwrap();
        assert_eq!(t.cpu, Choice::Off);
        assert_eq!(t.cpu.split(), (None, false));
        assert_eq!(Choice::<usize>::Auto.split(), (None, true));
        for bad in ["cpu = \"any\"\npriority = 1\n", "cpu = -1\npriority = 1\n"] {
            let e = toml::from_str::<T>(bad).unwrap_err().to_string();
            assert!(e.contains("\"auto\" or \"none\""), "{e}");
        }
    }
}
