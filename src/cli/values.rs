//! Flag values that are domain types: the library's enums as clap
//! `ValueEnum`s (names and help as `--help` lists them), and a value parser
//! that refuses a bad value with the settings type's own message.

use crate::camera::LensKind;
use crate::composite::Strategy;
use crate::error::Error;
use crate::raycast::PathUnit;
use crate::settings::StereoMode;
use clap::builder::PossibleValue;
use clap::ValueEnum;

// The domain enums as flag values (clap stays in the CLI): each value's
// name, and its help where `--help` lists one.

impl ValueEnum for LensKind {
    fn value_variants<'a>() -> &'a [Self] {
        &LensKind::ALL
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()))
    }
}

impl ValueEnum for StereoMode {
    fn value_variants<'a>() -> &'a [Self] {
        &[StereoMode::Pair, StereoMode::SideBySide, StereoMode::TopBottom]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(match self {
            StereoMode::Pair => "pair",
            StereoMode::SideBySide => "side-by-side",
            StereoMode::TopBottom => "top-bottom",
        }))
    }
}

impl ValueEnum for PathUnit {
    fn value_variants<'a>() -> &'a [Self] {
        &[PathUnit::Code, PathUnit::Depth]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self {
            PathUnit::Code => PossibleValue::new("code").help("Code length"),
            PathUnit::Depth => PossibleValue::new("depth").help("Fractions of the slab depth (yt's convention)"),
        })
    }
}

impl ValueEnum for Strategy {
    fn value_variants<'a>() -> &'a [Self] {
        &[Strategy::BinarySwap, Strategy::Tree]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self {
            Strategy::BinarySwap => PossibleValue::new("binary-swap")
                .help("Binary swap (radix-k for non-powers of two): each rank ends with 1/P of the image"),
            Strategy::Tree => {
                PossibleValue::new("tree").help("Tree reduction (yt's scheme): full images travel up a binary tree")
            }
        })
    }
}

/// A flag parsed by its settings type's `FromStr` (`--io`), refusing a bad
/// value with that type's own message, as the settings checks do (not
/// clap's "invalid value ... for ...").
#[derive(Clone, Debug)]
pub(super) struct SettingParser<T>(std::marker::PhantomData<T>);

impl<T> Default for SettingParser<T> {
    fn default() -> Self {
        SettingParser(std::marker::PhantomData)
    }
}

impl<T> clap::builder::TypedValueParser for SettingParser<T>
where
    T: std::str::FromStr<Err = Error> + Clone + Send + Sync + 'static,
{
    type Value = T;
    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> std::result::Result<T, clap::Error> {
        let text = value.to_str().ok_or_else(|| clap::Error::new(clap::error::ErrorKind::InvalidUtf8).with_cmd(cmd))?;
        text.parse().map_err(|e: Error| clap::Error::raw(clap::error::ErrorKind::InvalidValue, e))
    }
}
