//! Test hosts in network namespaces as the tests meet them: where namespaces cannot be made
//! (not root) a test prints SKIP and passes, unless `UAVBS_REQUIRE_TESTBED` is set (CI sets
//! it), where that is a failure.
use uavbs::fleet::testbed::{sweep_leftovers, Testbed, TestbedError, TestbedSpec};

/// `result`'s value, or None after a SKIP line where namespaces are unavailable and not
/// required; any other error fails the test.
fn or_skip<T>(result: Result<T, TestbedError>) -> Option<T> {
    match result {
        Ok(value) => Some(value),
        Err(TestbedError::Unavailable { why })
            if std::env::var_os("UAVBS_REQUIRE_TESTBED").is_none() =>
        {
            eprintln!("SKIP: {why}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// A testbed of `spec`, or None (SKIP) where namespaces are unavailable.
pub fn testbed_or_skip(spec: &TestbedSpec) -> Option<Testbed> {
    or_skip(Testbed::new(spec))
}

/// Whether test hosts can be made here (after sweeping what killed runs left), or false
/// (SKIP) where namespaces are unavailable.
pub fn test_hosts_available() -> bool {
    or_skip(sweep_leftovers()).is_some()
}
