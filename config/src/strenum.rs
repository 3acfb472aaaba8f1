//! Enumerations that appear in the TOML as strings (`pixel_format = "MJPG"`).
//!
//! They are parsed case-insensitively (a FourCC or a model name is easy to
//! type in the wrong case) and written back in their canonical spelling. A
//! value outside the set is refused with the whole set listed, and with the
//! closest spelling when one is near, so the message says what is allowed.

use crate::suggest::closest;

/// The error text of an unknown enumeration value. It starts with
/// "must be one of", which `load` uses to classify it as an invalid value.
pub(crate) fn not_one_of(value: &str, allowed: &[&str]) -> String {
    let list = allowed
        .iter()
        .map(|a| format!("\"{a}\""))
        .collect::<Vec<_>>()
        .join(", ");
    match closest(value, allowed.iter().copied()) {
        Some(near) => format!("must be one of {list}; did you mean \"{near}\"?"),
        None => format!("must be one of {list}"),
    }
}

/// Declares a string enumeration with serde, `FromStr`, `Display` and the
/// list of its spellings.
macro_rules! string_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident => $text:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $( $(#[$vmeta])* $variant, )+
        }

        impl $name {
            /// Every value, in the order of the documentation.
            pub const ALL: &'static [$name] = &[ $( $name::$variant, )+ ];
            /// The spellings accepted in the TOML (case-insensitive).
            pub const NAMES: &'static [&'static str] = &[ $( $text, )+ ];

            /// The canonical spelling, as written in the TOML.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )+
                }
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                $(
                    if s.eq_ignore_ascii_case($text) {
                        return Ok($name::$variant);
                    }
                )+
                Err($crate::strenum::not_one_of(s, Self::NAMES))
            }
        }

        impl ::serde::Serialize for $name {
            fn serialize<S: ::serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }

        impl<'de> ::serde::Deserialize<'de> for $name {
            fn deserialize<D: ::serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let text = <::std::borrow::Cow<'de, str> as ::serde::Deserialize>::deserialize(d)?;
                text.parse().map_err(<D::Error as ::serde::de::Error>::custom)
            }
        }
    };
}

pub(crate) use string_enum;
