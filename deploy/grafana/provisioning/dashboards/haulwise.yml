apiVersion: 1
providers:
  - name: haulwise
    folder: Haulwise
    type: file
    disableDeletion: true
    updateIntervalSeconds: 60
    options:
      path: /var/lib/grafana/dashboards
      foldersFromFilesStructure: false
