"""The hand-held remote: a pure Linux ``input_event`` codec, key tracking and debouncing, a python-evdev
backend (optional extra ``headrig[input]``), the ``remote`` device kind and a simulated remote
(``evtwin://``) that produces real input-event bytes."""
