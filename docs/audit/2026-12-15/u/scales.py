from rulebook.api import loads

units = ["km/h/s", "km/h^2", "km^2", "1/km", "km*km/km", "m/s/s", "mm/ms", "min^2", "1/h", "cm^-1", "deg", "deg/s", "km/min", "t*km/h", "gram", "g0", "km/h*h"]
for u in units:
    src = f'world {{ ego {{ x: float {u} }} object {{ d: float 1 }} }}\nrule r = 0\nrulebook b {{ r }}\n'
    try:
        b = loads(src)
        f = b.program.ego[0]
        print(f"{u:10s} scale={f.scale!r} dim={getattr(f.ty, 'unit', None)}")
    except Exception as e:
        print(f"{u:10s} ERROR {type(e).__name__}: {str(e).splitlines()[0]}")
