"""Study mode live: scheduled trials in participants' sessions, their recording, routes and pages.

:func:`app.study.compose.compose_study` is the composition root (store → service → live trials →
router); start reading there.
"""
