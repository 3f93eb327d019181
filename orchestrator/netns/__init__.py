"""One network namespace per robot (``--netns``, docs/netns.md): the namespaces, veth links
and routes (`network`), entering a namespace (`nsenter`) and the user-space relay that makes
link delay and loss (`relay`)."""
