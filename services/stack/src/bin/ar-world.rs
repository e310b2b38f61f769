//! `ar-world`: see `stack::service::world`.

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::World)
}
