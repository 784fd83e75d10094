//! One declaration per backend table: the raw serde struct of a device's
//! table (its own keys, then its backends' keys, in the order the
//! unknown-key message lists them), the backends' keys as a struct of
//! their own for the backends' validation, and the list of those keys, all
//! from one list of `key: type`.

/// Declares a device table's raw struct `$raw` (every key an `Option`,
/// `deny_unknown_fields`), the struct `$keys` of its backends' keys and
/// the method `$raw::$take` that moves those keys out; with
/// `first by $first`, also `$keys::$first`: the first of those keys the
/// file gives (which a backend without them reports).
macro_rules! backend_table {
    (
        $(#[$meta:meta])*
        struct $raw:ident {
            $( $(#[$fmeta:meta])* $field:ident: $ty:ty, )*
        }
        $(#[$kmeta:meta])*
        keys $keys:ident by $take:ident, first by $first:ident {
            $( $key:ident: $kty:ty, )*
        }
    ) => {
        backend_table! {
            $(#[$meta])*
            struct $raw {
                $( $(#[$fmeta])* $field: $ty, )*
            }
            $(#[$kmeta])*
            keys $keys by $take {
                $( $key: $kty, )*
            }
        }

        impl $keys {
            /// The first of the backends' keys the file gives, if any.
            pub(super) fn $first(&self) -> Option<&'static str> {
                [$( (self.$key.is_some(), stringify!($key)), )*]
                    .into_iter()
                    .find_map(|(set, key)| set.then_some(key))
            }
        }
    };
    (
        $(#[$meta:meta])*
        struct $raw:ident {
            $( $(#[$fmeta:meta])* $field:ident: $ty:ty, )*
        }
        $(#[$kmeta:meta])*
        keys $keys:ident by $take:ident {
            $( $key:ident: $kty:ty, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Default, serde::Deserialize)]
        #[serde(deny_unknown_fields, expecting = "a table")]
        pub(super) struct $raw {
            $( $(#[$fmeta])* pub(super) $field: Option<$ty>, )*
            $( pub(super) $key: Option<$kty>, )*
        }

        $(#[$kmeta])*
        #[derive(Debug, Default)]
        pub(super) struct $keys {
            $( pub(super) $key: Option<$kty>, )*
        }

        impl $raw {
            /// The backends' keys, moved out of the table.
            pub(super) fn $take(&mut self) -> $keys {
                $keys {
                    $( $key: self.$key.take(), )*
                }
            }
        }
    };
}

pub(super) use backend_table;
