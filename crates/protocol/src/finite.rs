//! Finite or refused: every floating-point field of a decoded message is
//! checked, whatever the message type, by walking the message with serde (so
//! that a field added later cannot escape the check). The decoders of both
//! wires call [`first_non_finite`] before a message leaves them.

use serde::ser::{self, Serialize};
use std::fmt;

/// The path of the first non-finite float of `value`, e.g. `dx_mm`,
/// `ticks[3].state.f1_n` or `kind.Done.wall_s` (an enum's variant is a
/// segment of its own, as in the JSON wire); `None` if every float is finite.
pub fn first_non_finite<T: Serialize + ?Sized>(value: &T) -> Option<String> {
    let mut walker = Walker::default();
    match value.serialize(&mut walker) {
        Ok(()) => None,
        Err(Found) => Some(walker.path()),
    }
}

/// A float that is not finite was found (the walk stops there).
#[derive(Debug)]
struct Found;

impl fmt::Display for Found {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("non-finite float")
    }
}

impl std::error::Error for Found {}

impl ser::Error for Found {
    fn custom<M: fmt::Display>(_: M) -> Self {
        Found
    }
}

#[derive(Debug, Clone, Copy)]
enum Segment {
    Field(&'static str),
    Index(usize),
}

/// Walks a value and keeps the path to where it is.
#[derive(Default)]
struct Walker {
    path: Vec<Segment>,
    /// The index of the next element of each sequence being walked.
    next_index: Vec<usize>,
}

impl Walker {
    fn path(&self) -> String {
        let mut text = String::new();
        for segment in &self.path {
            match segment {
                Segment::Field(name) if text.is_empty() => text.push_str(name),
                Segment::Field(name) => {
                    text.push('.');
                    text.push_str(name);
                }
                Segment::Index(i) => text.push_str(&format!("[{i}]")),
            }
        }
        text
    }

    fn float(&mut self, value: f64) -> Result<(), Found> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(Found)
        }
    }

    fn within<T: Serialize + ?Sized>(&mut self, segment: Segment, value: &T) -> Result<(), Found> {
        self.path.push(segment);
        value.serialize(&mut *self)?;
        self.path.pop();
        Ok(())
    }

    fn element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
        let index = self.next_index.last_mut().expect("inside a sequence");
        let segment = Segment::Index(*index);
        *index += 1;
        self.within(segment, value)
    }

    fn begin_sequence(&mut self) -> &mut Self {
        self.next_index.push(0);
        self
    }

    fn end_sequence(&mut self) -> Result<(), Found> {
        self.next_index.pop();
        Ok(())
    }

    fn begin_variant(&mut self, variant: &'static str) -> &mut Self {
        self.path.push(Segment::Field(variant));
        self
    }

    fn end_variant(&mut self) -> Result<(), Found> {
        self.path.pop();
        Ok(())
    }
}

/// Leaves that hold no float.
macro_rules! no_float {
    ($($method:ident($type:ty)),+ $(,)?) => {
        $(fn $method(self, _: $type) -> Result<(), Found> {
            Ok(())
        })+
    };
}

/// The variants with content: a segment of their own, then (a tuple
/// variant's) a sequence.
macro_rules! variants {
    ($($method:ident $(=> $then:ident)?),+) => {
        $(fn $method(
            self,
            _: &'static str,
            _: u32,
            variant: &'static str,
            _: usize,
        ) -> Result<Self, Found> {
            Ok(self.begin_variant(variant)$(.$then())?)
        })+
    };
}

impl ser::Serializer for &mut Walker {
    type Ok = ();
    type Error = Found;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Self;
    type SerializeMap = Self;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;

    no_float!(
        serialize_bool(bool),
        serialize_i8(i8),
        serialize_i16(i16),
        serialize_i32(i32),
        serialize_i64(i64),
        serialize_i128(i128),
        serialize_u8(u8),
        serialize_u16(u16),
        serialize_u32(u32),
        serialize_u64(u64),
        serialize_u128(u128),
        serialize_char(char),
        serialize_str(&str),
        serialize_bytes(&[u8]),
        serialize_unit_struct(&'static str),
    );

    fn serialize_f32(self, value: f32) -> Result<(), Found> {
        self.float(value.into())
    }

    fn serialize_f64(self, value: f64) -> Result<(), Found> {
        self.float(value)
    }

    fn serialize_none(self) -> Result<(), Found> {
        Ok(())
    }

    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> Result<(), Found> {
        value.serialize(self)
    }

    fn serialize_unit(self) -> Result<(), Found> {
        Ok(())
    }

    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Result<(), Found> {
        Ok(())
    }

    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<(), Found> {
        value.serialize(self)
    }

    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<(), Found> {
        self.within(Segment::Field(variant), value)
    }

    fn serialize_seq(self, _: Option<usize>) -> Result<Self, Found> {
        Ok(self.begin_sequence())
    }

    fn serialize_tuple(self, _: usize) -> Result<Self, Found> {
        Ok(self.begin_sequence())
    }

    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, Found> {
        Ok(self.begin_sequence())
    }

    fn serialize_map(self, _: Option<usize>) -> Result<Self, Found> {
        Ok(self)
    }

    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, Found> {
        Ok(self)
    }

    variants!(serialize_tuple_variant => begin_sequence, serialize_struct_variant);
}

/// The sequences whose elements are walked one by one.
macro_rules! sequence {
    ($($trait:ident::$method:ident),+ $(,)?) => {
        $(impl ser::$trait for &mut Walker {
            type Ok = ();
            type Error = Found;
            fn $method<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
                self.element(value)
            }
            fn end(self) -> Result<(), Found> {
                self.end_sequence()
            }
        })+
    };
}

sequence!(
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
);

impl ser::SerializeTupleVariant for &mut Walker {
    type Ok = ();
    type Error = Found;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
        self.element(value)
    }
    fn end(self) -> Result<(), Found> {
        self.end_sequence()?;
        self.end_variant()
    }
}

impl ser::SerializeMap for &mut Walker {
    type Ok = ();
    type Error = Found;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result<(), Found> {
        key.serialize(&mut **self)
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
        self.within(Segment::Field("<value>"), value)
    }
    fn end(self) -> Result<(), Found> {
        Ok(())
    }
}

/// The structs whose fields are walked by name (a variant's ends its variant).
macro_rules! structs {
    ($($trait:ident, variant: $variant:expr);+ $(;)?) => {
        $(impl ser::$trait for &mut Walker {
            type Ok = ();
            type Error = Found;
            fn serialize_field<T: Serialize + ?Sized>(
                &mut self,
                name: &'static str,
                value: &T,
            ) -> Result<(), Found> {
                self.within(Segment::Field(name), value)
            }
            fn end(self) -> Result<(), Found> {
                if $variant {
                    self.end_variant()
                } else {
                    Ok(())
                }
            }
        })+
    };
}

structs!(SerializeStruct, variant: false; SerializeStructVariant, variant: true);

#[cfg(test)]
mod tests {
    use super::first_non_finite;
    use serde::Serialize;

    #[derive(Serialize)]
    enum Kind {
        Done { wall_s: f64 },
        Pair(u8, f64),
        Plain(f64),
    }

    #[derive(Serialize)]
    struct Inner {
        dx_mm: [f64; 2],
        maybe: Option<f64>,
    }

    #[derive(Serialize)]
    struct Outer {
        n: u64,
        ticks: Vec<Inner>,
        kind: Kind,
    }

    fn outer(kind: Kind, second: f64) -> Outer {
        Outer {
            n: 1,
            ticks: vec![
                Inner {
                    dx_mm: [0.0, 1.0],
                    maybe: None,
                },
                Inner {
                    dx_mm: [2.0, second],
                    maybe: Some(3.0),
                },
            ],
            kind,
        }
    }

    #[test]
    fn names_the_path_of_the_first_non_finite_float() {
        assert_eq!(first_non_finite(&outer(Kind::Plain(1.0), 4.0)), None);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(
                first_non_finite(&outer(Kind::Plain(1.0), bad)).as_deref(),
                Some("ticks[1].dx_mm[1]")
            );
        }
        for (kind, path) in [
            (Kind::Done { wall_s: f64::NAN }, "kind.Done.wall_s"),
            (Kind::Pair(1, f64::NAN), "kind.Pair[1]"),
            (Kind::Plain(f64::NAN), "kind.Plain"),
        ] {
            assert_eq!(first_non_finite(&outer(kind, 4.0)).as_deref(), Some(path));
        }
        assert_eq!(first_non_finite(&Some(f32::NAN)).as_deref(), Some(""));
    }
}
