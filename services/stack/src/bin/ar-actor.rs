//! `ar-actor`: see `stack::service::actor`.

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Actor)
}
