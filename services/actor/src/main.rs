//! `ar-actor`: the thin binary over [`ar_actor::run`].

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Actor, ar_actor::run)
}
