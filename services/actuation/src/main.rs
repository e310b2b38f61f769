//! `ar-actuation`: the thin binary over [`ar_actuation::run`].

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Actuation, ar_actuation::run)
}
