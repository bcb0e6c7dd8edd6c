//! MAVLink connection strings: any text is refused with an error or parses into an address
//! that prints back as itself; nothing panics.
#![no_main]

use fiducial_lander::vehicle::mavlink::address::Address;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(a) = Address::parse(text) {
        assert_eq!(Address::parse(&a.to_string()), Ok(a));
    }
});
