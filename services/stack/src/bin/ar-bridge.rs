//! `ar-bridge`: see `stack::service::bridge`.

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Bridge)
}
