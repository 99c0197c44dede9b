"""IAGF-SA study mode: protocol, schedule, questionnaires, storage, recording and analysis."""
