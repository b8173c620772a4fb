"""The guidance studio (Viser web app): `omniguide studio`.

app.py         StudioApp: composes the panels and the parts below, computes the previews
stage.py       the world, its cloud, the arm and the contacts as the scene shows them
execution.py   executing h actions and eval's rollout, on the worker
store.py       SessionStore: the session, its file and its listeners (no viser)
state.py       Session and its file format; ranges.py the sliders' ranges
*_panel.py     one class per GUI folder owning its typed handles: Scene, Fields, Wrist path,
               Wrist path from video, Guidance, Watch, Views, Execute, Config
hooks.py       what a panel may ask of the studio (notify, submit a job)
preview.py     computing a preview; views.py and drawing.py what it shows, as pure functions;
               preview_drawer.py draws what each control asks for, painter.py pushes
               a drawing to the scene; scene_clicks.py what a click in the scene does
worker.py      the worker where the newest request wins
episodes.py    a rollout's report line and clearance
clouds.py, cloud_world.py, field_points.py, wrist_import.py: uploaded clouds (as points and as
               a world's boxes), the field's point sets, wrist paths read from files
panda.py       the Panda's meshes (the arm and the ghost)
command.py     `omniguide studio`'s entry
"""
