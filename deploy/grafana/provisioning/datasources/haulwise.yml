apiVersion: 1
datasources:
  - name: Prometheus
    uid: haulwise-prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
  - name: Haulwise PostgreSQL
    uid: haulwise-postgres
    type: grafana-postgresql-datasource
    access: proxy
    url: postgres:5432
    user: haulwise
    jsonData:
      database: haulwise
      sslmode: disable
      postgresVersion: 1500
    secureJsonData:
      password: $HAULWISE_PG_PASSWORD
