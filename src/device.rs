//! Device selection and the versions of the native libraries.
