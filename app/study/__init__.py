"""Study mode live: scheduled trials in participants' sessions, their recording, routes and pages."""
