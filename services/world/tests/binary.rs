//! The `ar-world` binary itself (building it here also puts it where the stack tests find it).

#[test]
fn refuses_an_unknown_setting_by_name() {
    stack_tests::assert_refuses_unknown_setting(env!("CARGO_BIN_EXE_ar-world"), "world");
}
