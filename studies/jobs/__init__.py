"""Jobs behind the commands: reproduce, verify, generate, firmware builds and processor-in-the-loop runs."""
